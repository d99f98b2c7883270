//! Library generation (in progress).
