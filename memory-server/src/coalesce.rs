//! Write coalescing for the HTTP/2 connections of the server and the client.
//!
//! h2 writes a large DATA frame straight from the message buffer (vectored) and must flush it
//! before it can queue the next frame, so a unary gRPC answer goes out as two writes, the
//! HEADERS + DATA and then the trailers; a client's request goes out as HEADERS, then DATA.
//! On loopback every write is one TCP segment, one pass through the network stack and often
//! one wake-up of the peer: the per-request cost that the service pays on top of the
//! refinement. [`CoalescingIo`] copies the writes into one buffer and defers the first flush of
//! a burst by one scheduler pass: that flush answers `Pending` (the flush is not done) after
//! waking its task, so the connection is polled again at once, and the frames queued meanwhile
//! (the trailers a handler produced in between) go out in the same write when the flush is
//! polled again. A flush reports `Ready(Ok)` only once every buffered byte was written and the
//! inner object flushed; a full buffer is written at once.

use std::io;
use std::pin::Pin;
use std::task::{Context, Poll};
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};

/// Buffered bytes beyond which a write first drains the buffer.
const MAX_BUFFERED: usize = 256 << 10;

/// An I/O object whose writes are gathered and sent together (see the module docs).
#[derive(Debug)]
pub struct CoalescingIo<T> {
    inner: T,
    buf: Vec<u8>,
    /// Bytes of `buf` already written.
    written: usize,
    /// A flush was deferred: the next one writes.
    deferred: bool,
}

impl<T> CoalescingIo<T> {
    /// Wraps `inner`.
    pub fn new(inner: T) -> Self {
        Self { inner, buf: Vec::new(), written: 0, deferred: false }
    }

    /// The wrapped object.
    pub fn get_ref(&self) -> &T {
        &self.inner
    }
}

impl<T: AsyncWrite + Unpin> CoalescingIo<T> {
    /// Writes out everything buffered.
    fn poll_drain(&mut self, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        while self.written < self.buf.len() {
            let n = std::task::ready!(Pin::new(&mut self.inner).poll_write(cx, &self.buf[self.written..]))?;
            if n == 0 {
                return Poll::Ready(Err(io::ErrorKind::WriteZero.into()));
            }
            self.written += n;
        }
        self.buf.clear();
        self.written = 0;
        self.deferred = false;
        Poll::Ready(Ok(()))
    }

    fn make_room(&mut self, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        if self.buf.len() >= MAX_BUFFERED {
            std::task::ready!(self.poll_drain(cx))?;
        }
        Poll::Ready(Ok(()))
    }
}

impl<T: AsyncRead + Unpin> AsyncRead for CoalescingIo<T> {
    fn poll_read(self: Pin<&mut Self>, cx: &mut Context<'_>, out: &mut ReadBuf<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().inner).poll_read(cx, out)
    }
}

impl<T: AsyncWrite + Unpin> AsyncWrite for CoalescingIo<T> {
    fn poll_write(self: Pin<&mut Self>, cx: &mut Context<'_>, data: &[u8]) -> Poll<io::Result<usize>> {
        let me = self.get_mut();
        std::task::ready!(me.make_room(cx))?;
        me.buf.extend_from_slice(data);
        Poll::Ready(Ok(data.len()))
    }

    fn poll_write_vectored(self: Pin<&mut Self>, cx: &mut Context<'_>, bufs: &[io::IoSlice<'_>]) -> Poll<io::Result<usize>> {
        let me = self.get_mut();
        std::task::ready!(me.make_room(cx))?;
        let mut n = 0;
        for b in bufs {
            me.buf.extend_from_slice(b);
            n += b.len();
        }
        Poll::Ready(Ok(n))
    }

    fn is_write_vectored(&self) -> bool {
        true
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        let me = self.get_mut();
        if me.written < me.buf.len() {
            if !me.deferred {
                // First flush of a burst: not done yet; poll again after one pass of the
                // scheduler, so that the frames queued during it join this write.
                me.deferred = true;
                cx.waker().wake_by_ref();
                return Poll::Pending;
            }
            std::task::ready!(me.poll_drain(cx))?;
        }
        me.deferred = false;
        Pin::new(&mut me.inner).poll_flush(cx)
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        let me = self.get_mut();
        std::task::ready!(me.poll_drain(cx))?;
        Pin::new(&mut me.inner).poll_shutdown(cx)
    }
}

impl<T: tonic::transport::server::Connected> tonic::transport::server::Connected for CoalescingIo<T> {
    type ConnectInfo = T::ConnectInfo;

    fn connect_info(&self) -> Self::ConnectInfo {
        self.inner.connect_info()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tokio::io::AsyncWriteExt;

    /// Counts the writes that reach the inner object.
    #[derive(Default)]
    struct Recorder {
        writes: Vec<Vec<u8>>,
    }

    impl AsyncRead for Recorder {
        fn poll_read(self: Pin<&mut Self>, _cx: &mut Context<'_>, _out: &mut ReadBuf<'_>) -> Poll<io::Result<()>> {
            Poll::Ready(Ok(()))
        }
    }

    impl AsyncWrite for Recorder {
        fn poll_write(self: Pin<&mut Self>, _cx: &mut Context<'_>, data: &[u8]) -> Poll<io::Result<usize>> {
            // a short write, to exercise the partial-write path
            let n = data.len().min(1000);
            self.get_mut().writes.push(data[..n].to_vec());
            Poll::Ready(Ok(n))
        }
        fn poll_flush(self: Pin<&mut Self>, _cx: &mut Context<'_>) -> Poll<io::Result<()>> {
            Poll::Ready(Ok(()))
        }
        fn poll_shutdown(self: Pin<&mut Self>, _cx: &mut Context<'_>) -> Poll<io::Result<()>> {
            Poll::Ready(Ok(()))
        }
    }

    /// Polls a flush once, with a waker that records whether it was woken.
    fn poll_flush_once<T: AsyncWrite + Unpin>(io: &mut CoalescingIo<T>) -> (Poll<io::Result<()>>, bool) {
        struct Flag(std::sync::atomic::AtomicBool);
        impl std::task::Wake for Flag {
            fn wake(self: std::sync::Arc<Self>) {
                self.0.store(true, std::sync::atomic::Ordering::SeqCst);
            }
        }
        let flag = std::sync::Arc::new(Flag(std::sync::atomic::AtomicBool::new(false)));
        let waker = std::task::Waker::from(flag.clone());
        let r = Pin::new(io).poll_flush(&mut Context::from_waker(&waker));
        (r, flag.0.load(std::sync::atomic::Ordering::SeqCst))
    }

    #[tokio::test(flavor = "current_thread")]
    async fn a_burst_goes_out_in_one_write_and_nothing_is_lost() {
        let mut io = CoalescingIo::new(Recorder::default());
        io.write_all(b"headers+data").await.unwrap();
        // The first flush of a burst is deferred: not done, and the task woken to poll again.
        let (r, woken) = poll_flush_once(&mut io);
        assert!(r.is_pending() && woken, "deferred flush must be Pending and wake its task");
        assert!(io.get_ref().writes.is_empty());
        // what is queued meanwhile joins the same write at the next poll of the flush
        io.write_all(b"|trailers").await.unwrap();
        let (r, _) = poll_flush_once(&mut io);
        assert!(matches!(r, Poll::Ready(Ok(()))));
        assert_eq!(io.get_ref().writes, vec![b"headers+data|trailers".to_vec()]);
        // an awaited flush returns only once the bytes are out
        io.write_all(b"ping").await.unwrap();
        io.flush().await.unwrap();
        assert_eq!(io.get_ref().writes.last().unwrap(), b"ping");
        // nothing buffered: a flush is done at once
        assert!(matches!(poll_flush_once(&mut io).0, Poll::Ready(Ok(()))));
        // a large write goes out in pieces and whole, in order
        let big: Vec<u8> = (0..(MAX_BUFFERED + 5000)).map(|i| (i % 251) as u8).collect();
        io.write_all(&big).await.unwrap();
        io.write_all(b"tail").await.unwrap();
        io.shutdown().await.unwrap();
        let sent: Vec<u8> = io.get_ref().writes.iter().skip(2).flatten().copied().collect();
        assert_eq!(sent.len(), big.len() + 4);
        assert_eq!(&sent[..big.len()], &big[..]);
        assert_eq!(&sent[big.len()..], b"tail");
    }

    /// Accepts a few bytes per write, and every other write attempt is not ready (as a full
    /// socket buffer): the flush must still hand everything over before it reports done.
    #[derive(Default)]
    struct Trickle {
        out: Vec<u8>,
        attempts: usize,
        inner_flushes: usize,
    }

    impl AsyncWrite for Trickle {
        fn poll_write(self: Pin<&mut Self>, cx: &mut Context<'_>, data: &[u8]) -> Poll<io::Result<usize>> {
            let me = self.get_mut();
            me.attempts += 1;
            if me.attempts.is_multiple_of(2) {
                cx.waker().wake_by_ref();
                return Poll::Pending;
            }
            let n = data.len().min(1 + me.attempts % 7);
            me.out.extend_from_slice(&data[..n]);
            Poll::Ready(Ok(n))
        }
        fn poll_flush(self: Pin<&mut Self>, _cx: &mut Context<'_>) -> Poll<io::Result<()>> {
            self.get_mut().inner_flushes += 1;
            Poll::Ready(Ok(()))
        }
        fn poll_shutdown(self: Pin<&mut Self>, _cx: &mut Context<'_>) -> Poll<io::Result<()>> {
            Poll::Ready(Ok(()))
        }
    }

    #[tokio::test(flavor = "current_thread")]
    async fn a_flush_is_done_only_when_every_byte_is_written() {
        let mut io = CoalescingIo::new(Trickle::default());
        let mut expected = Vec::new();
        for round in 0..20u8 {
            let frame: Vec<u8> = (0..(round as usize * 37 + 5)).map(|i| (i as u8).wrapping_mul(round)).collect();
            io.write_all(&frame).await.unwrap();
            expected.extend_from_slice(&frame);
            // Poll by hand, as h2 does: every Ready(Ok) must mean "all written and flushed".
            loop {
                let flushes = io.get_ref().inner_flushes;
                match poll_flush_once(&mut io).0 {
                    Poll::Ready(r) => {
                        r.unwrap();
                        assert_eq!(io.get_ref().out, expected, "round {round}: flush reported done with bytes still buffered");
                        assert_eq!(io.get_ref().inner_flushes, flushes + 1, "the inner object is flushed too");
                        break;
                    }
                    Poll::Pending => continue,
                }
            }
        }
        io.write_all(b"last").await.unwrap();
        io.flush().await.unwrap();
        expected.extend_from_slice(b"last");
        assert_eq!(io.get_ref().out, expected);
    }
}
