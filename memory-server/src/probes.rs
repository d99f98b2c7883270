//! The standard gRPC probes beside the memory service: `grpc.health.v1.Health` (what load
//! balancers, Kubernetes' gRPC probes and `grpc_health_probe` ask; SERVING until the drain
//! starts) and server reflection v1 and v1alpha (`grpcurl` lists and calls the service without
//! the `.proto`). Neither needs the token.

use super::proto::memory_service_server::MemoryServiceServer;
use super::MemoryServiceImpl;
use tonic::server::NamedService;
use tonic_health::server::HealthReporter;
use tonic_health::ServingStatus;

/// The encoded descriptor set of `proto/memmo_memory.proto` (written by build.rs).
pub const FILE_DESCRIPTOR_SET: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/memmo_memory_descriptor.bin"));

/// The memory service's name in health checks and reflection.
pub const SERVICE_NAME: &str = <MemoryServiceServer<MemoryServiceImpl> as NamedService>::NAME;

/// Health reports of a server.
#[derive(Clone, Debug)]
pub struct Health {
    reporter: HealthReporter,
}

impl Health {
    /// The reporter and the service to add to the router; the memory service and the server
    /// as a whole ("") start SERVING.
    pub async fn new() -> (Self, tonic_health::pb::health_server::HealthServer<impl tonic_health::pb::health_server::Health>) {
        let (reporter, service) = tonic_health::server::health_reporter();
        reporter.set_service_status(SERVICE_NAME, ServingStatus::Serving).await;
        (Self { reporter }, service)
    }

    /// The drain started: NOT_SERVING, so balancers stop sending queries.
    pub async fn draining(&self) {
        for name in ["", SERVICE_NAME] {
            self.reporter.set_service_status(name, ServingStatus::NotServing).await;
        }
    }
}

/// Reflection v1 and v1alpha over the memory service and the health service.
pub fn reflection() -> Result<
    (
        tonic_reflection::server::v1::ServerReflectionServer<impl tonic_reflection::server::v1::ServerReflection>,
        tonic_reflection::server::v1alpha::ServerReflectionServer<impl tonic_reflection::server::v1alpha::ServerReflection>,
    ),
    tonic_reflection::server::Error,
> {
    let builder = || {
        tonic_reflection::server::Builder::configure()
            .register_encoded_file_descriptor_set(FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
    };
    Ok((builder().build_v1()?, builder().build_v1alpha()?))
}
