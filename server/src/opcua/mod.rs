//! The cell over OPC UA (`serve --opcua ADDR`, docs/opcua.md): what PLCs and
//! manufacturing systems speak. An `async-opcua` server on the same tokio
//! runtime as the HTTP API, beside it: the same goals, the same rules.
//!
//! ## Layout
//!
//! | file | what it holds |
//! | --- | --- |
//! | `mod.rs` | [`OpcUaOptions`], [`bind`] (address checks, the listener, the certificate) and [`Bound::start`] (the server, its publisher) → [`OpcUa`] |
//! | [`nodes`] | the address space: the `Cell` object under `Objects`, its variables and methods ([`nodes::CellNodes`], the node manager) |
//! | [`methods`] | the `Cell` object's methods ([`methods::Method`]), their arguments read and checked, each an operation of [`crate::ops`] (as its REST twin is), and the goal book read for `GoalStatus` |
//! | [`publish`] | the task that copies the state snapshot into the variables at [`RATE_HZ`] |
//! | [`security`] | endpoints and security policies for an address, the application certificate, who may call what ([`security::CellAuth`]) |
//!
//! Nothing here touches the control thread: the variables are read from the
//! snapshot cell the API reads ([`crate::runtime::latest::Latest`]), on a
//! tokio task; method calls are async node manager calls
//! (`InMemoryNodeManagerImpl::call`) that await the API's functions like a
//! REST handler does, so planning runs on the blocking pool and the goals
//! thread is asked through its channel.

pub mod methods;
pub mod nodes;
pub mod publish;
pub mod security;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use opcua::server::node_manager::memory::InMemoryNodeManager;
use opcua::server::{ServerBuilder, ServerHandle};
use opcua::types::NodeId;
use tokio::net::TcpListener;
use tokio::task::JoinHandle;

use crate::ops::Services;
use crate::ops::Token;

/// The namespace of the cell's nodes.
pub const NAMESPACE: &str = "urn:cabletwin";

/// The object's node id and browse name.
pub const CELL: &str = "Cell";

/// The node id of `Cell`'s member `name` (a variable or a method).
pub fn node_id(ns: u16, name: &str) -> NodeId {
    NodeId::new(ns, format!("{CELL}.{name}"))
}

/// Updates per second.
pub const RATE_HZ: f64 = 20.0;

/// OPC UA sessions at most, over all clients: each session's method calls
/// are charged to a request bucket of its own (`ops::limits`), so the
/// sessions bound what OPC UA clients can ask in all.
pub const MAX_SESSIONS: usize = 32;

/// The fastest sampling and publishing interval a client is given, ms (one
/// update period: there is nothing faster to see).
pub const MIN_INTERVAL_MS: f64 = 1000.0 / RATE_HZ;

/// The server's application URI (also in its certificate). Not
/// [`NAMESPACE`]: the server's own diagnostics live in a namespace of that
/// name.
pub const APPLICATION_URI: &str = "urn:cabletwin:server";

/// The endpoint's path: `opc.tcp://ADDR/`.
pub const ENDPOINT_PATH: &str = "/";

/// What `--opcua` and the flags beside it say.
#[derive(Debug, Clone)]
pub struct OpcUaOptions {
    /// Where to listen (`--opcua ADDR`; port 0: any free port).
    pub addr: SocketAddr,
    /// The folder of the certificate, its private key and the trusted and
    /// rejected client certificates (`--opcua-pki DIR`).
    pub pki: PathBuf,
    /// The operator token (`--token`): the password method calls that change
    /// something need.
    pub token: Option<Token>,
    /// `--no-auth`: allow a non-loopback address without a token.
    pub no_auth: bool,
}

/// Why the OPC UA server did not start.
#[derive(Debug, thiserror::Error)]
pub enum OpcUaError {
    /// A non-loopback address and no token: anyone who reaches the port
    /// could drive the robot.
    #[error(
        "{0}: not a loopback address, and no --token: anyone who reaches this port could \
         drive the robot. Give --token T (or CABLETWIN_TOKEN), or --no-auth to run open anyway"
    )]
    Open(SocketAddr),
    /// The address cannot be listened on (busy, not this machine's, no rights).
    #[error("{0}: cannot listen there: {1}")]
    Listen(SocketAddr, std::io::Error),
    /// The certificate folder, the certificate or its key.
    #[error(transparent)]
    Certificate(#[from] security::PkiError),
    /// async-opcua refused the configuration.
    #[error("the OPC UA server cannot be built: {0}")]
    Build(String),
}

/// The listener bound and the certificate in place, before the twin starts:
/// every way the OPC UA server can fail to start has been tried.
pub struct Bound {
    listener: TcpListener,
    addr: SocketAddr,
    opts: OpcUaOptions,
}

/// Checks the address, binds it and makes or reads the application
/// certificate (`pki/own/cert.der`, `pki/private/private.pem`).
pub async fn bind(opts: OpcUaOptions) -> Result<Bound, OpcUaError> {
    if !opts.addr.ip().is_loopback() && opts.token.is_none() && !opts.no_auth {
        return Err(OpcUaError::Open(opts.addr));
    }
    let listener = TcpListener::bind(opts.addr)
        .await
        .map_err(|e| OpcUaError::Listen(opts.addr, e))?;
    let addr = listener
        .local_addr()
        .map_err(|e| OpcUaError::Listen(opts.addr, e))?;
    security::ensure_certificate(&opts.pki, &security::host_name(addr.ip()))?;
    Ok(Bound {
        listener,
        addr,
        opts,
    })
}

impl Bound {
    /// The bound address (the port is the real one with port 0).
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// Builds the server over `app` and runs it, with its publisher, on the
    /// current tokio runtime.
    pub fn start(self, services: std::sync::Arc<Services>) -> Result<OpcUa, OpcUaError> {
        let host = security::host_name(self.addr.ip());
        let auth = Arc::new(security::CellAuth::new(self.opts.token.clone()));
        let mut builder = ServerBuilder::new()
            .application_name("cabletwin")
            .application_uri(APPLICATION_URI)
            .product_uri("urn:cabletwin")
            .build_info(opcua::types::BuildInfo {
                product_uri: "urn:cabletwin".into(),
                manufacturer_name: "cabletwin".into(),
                product_name: "cabletwin".into(),
                software_version: env!("CARGO_PKG_VERSION").into(),
                build_number: env!("CARGO_PKG_VERSION").into(),
                build_date: opcua::types::DateTime::now(),
            })
            .host(host)
            .port(self.addr.port())
            .pki_dir(self.opts.pki.clone())
            .create_sample_keypair(false)
            .trust_client_certs(false)
            .discovery_urls(vec![ENDPOINT_PATH.to_string()])
            .with_authenticator(auth)
            .with_node_manager(nodes::builder(services.clone()))
            // The variables change at publish::RATE_HZ: sampling and
            // publishing as fast as that, the subscriptions looked at often
            // enough to keep the pace.
            .subscription_poll_interval_ms(publish::POLL_MS)
            .diagnostics_enabled(false);
        for (id, endpoint) in security::endpoints(self.addr.ip()) {
            builder = builder.add_endpoint(id, endpoint);
        }
        let limits = builder.limits_mut();
        limits.max_sessions = MAX_SESSIONS;
        limits.subscriptions.min_sampling_interval_ms = MIN_INTERVAL_MS;
        limits.subscriptions.min_publishing_interval_ms = MIN_INTERVAL_MS;
        let (server, handle) = builder.build().map_err(OpcUaError::Build)?;
        let cell = handle
            .node_managers()
            .get_of_type::<InMemoryNodeManager<nodes::CellNodes>>()
            .ok_or_else(|| OpcUaError::Build("the cell's node manager is missing".into()))?;
        let publisher = publish::spawn(services, cell, handle.subscriptions().clone());
        let server = tokio::spawn(async move {
            if let Err(e) = server.run_with(self.listener).await {
                tracing::error!("OPC UA server stopped: {e}");
            }
        });
        Ok(OpcUa {
            addr: self.addr,
            handle,
            server,
            publisher,
        })
    }
}

/// The running OPC UA server.
pub struct OpcUa {
    addr: SocketAddr,
    handle: ServerHandle,
    server: JoinHandle<()>,
    publisher: JoinHandle<()>,
}

impl OpcUa {
    /// The endpoint URL, `opc.tcp://ADDR/`.
    pub fn endpoint_url(&self) -> String {
        format!("opc.tcp://{}{ENDPOINT_PATH}", self.addr)
    }

    /// Closes the sessions and stops listening (at most 2 s).
    pub async fn shutdown(self) {
        self.publisher.abort();
        self.handle.cancel();
        if tokio::time::timeout(Duration::from_secs(2), self.server)
            .await
            .is_err()
        {
            tracing::warn!("OPC UA server still closing after 2 s; leaving it");
        }
    }
}
