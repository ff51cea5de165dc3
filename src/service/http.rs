//! The HTTP task: `/metrics` (OpenMetrics text), `/healthz` (the process and its runtime are
//! alive) and `/readyz` (the gateway is doing its job: a fresh solution, the output bus up).
//!
//! Owns the routes and readiness rules only; metric values come from [`super::metrics`] and
//! readiness facts from the other tasks through [`Readiness`].

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

use axum::extract::State;
use axum::http::{header, StatusCode};
use axum::response::IntoResponse;
use axum::routing::get;
use axum::Router;
use prometheus_client::registry::Registry;
use tokio::net::TcpListener;

/// Facts the other tasks publish for `/readyz`.
#[derive(Debug, Default)]
pub struct Readiness {
    /// Wall-clock time (unix seconds, f64 bits) of the last solution, 0 = none yet.
    last_solution_unix: AtomicU64,
    pub output_up: AtomicBool,
    /// Whether an output bus is configured at all (readiness does not wait for it otherwise).
    pub output_required: AtomicBool,
    /// One flag per configured input interface, true while it is open and up.
    pub inputs: Vec<AtomicBool>,
    pub serial_up: AtomicBool,
    /// Input frames and GNSS epochs dropped because the navigator lagged (all sources).
    pub input_drops: AtomicU64,
}

/// A solution older than this makes the gateway not ready.
const SOLUTION_FRESH_S: f64 = 2.0;

impl Readiness {
    pub fn new(n_inputs: usize, output_required: bool) -> Self {
        Self {
            inputs: (0..n_inputs).map(|_| AtomicBool::new(false)).collect(),
            output_required: AtomicBool::new(output_required),
            ..Self::default()
        }
    }

    pub fn inputs_up(&self) -> usize {
        self.inputs
            .iter()
            .filter(|f| f.load(Ordering::Relaxed))
            .count()
    }

    pub fn solution_at(&self, unix_s: f64) {
        self.last_solution_unix
            .store(unix_s.to_bits(), Ordering::Relaxed);
    }

    /// `Ok(())` when ready, else the reasons.
    pub fn check(&self, now_unix: f64) -> Result<(), String> {
        let mut why = Vec::new();
        let last = f64::from_bits(self.last_solution_unix.load(Ordering::Relaxed));
        if last == 0.0 {
            why.push("no navigation solution yet".to_string());
        } else if now_unix - last > SOLUTION_FRESH_S {
            why.push(format!("last solution {:.1} s ago", now_unix - last));
        }
        if self.output_required.load(Ordering::Relaxed) && !self.output_up.load(Ordering::Relaxed) {
            why.push("output CAN interface down".into());
        }
        if !self.inputs.is_empty() && self.inputs_up() == 0 {
            why.push("no input CAN interface up".into());
        }
        if why.is_empty() {
            Ok(())
        } else {
            Err(why.join("; "))
        }
    }
}

#[derive(Clone)]
struct AppState {
    registry: Arc<Registry>,
    ready: Arc<Readiness>,
}

pub fn router(registry: Arc<Registry>, ready: Arc<Readiness>) -> Router {
    Router::new()
        .route("/metrics", get(metrics))
        .route("/healthz", get(|| async { "ok\n" }))
        .route("/readyz", get(readyz))
        .with_state(AppState { registry, ready })
}

async fn metrics(State(s): State<AppState>) -> impl IntoResponse {
    (
        [(
            header::CONTENT_TYPE,
            "application/openmetrics-text; version=1.0.0; charset=utf-8",
        )],
        super::metrics::encode(&s.registry),
    )
}

async fn readyz(State(s): State<AppState>) -> impl IntoResponse {
    match s.ready.check(super::now_unix()) {
        Ok(()) => (StatusCode::OK, "ready\n".to_string()),
        Err(why) => (
            StatusCode::SERVICE_UNAVAILABLE,
            format!("not ready: {why}\n"),
        ),
    }
}

/// Binds first (so a bad address fails at start, not later), then serves until `shutdown`.
pub async fn bind(addr: SocketAddr) -> std::io::Result<TcpListener> {
    TcpListener::bind(addr).await
}

pub async fn serve(
    listener: TcpListener,
    registry: Arc<Registry>,
    ready: Arc<Readiness>,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    axum::serve(listener, router(registry, ready))
        .with_graceful_shutdown(shutdown)
        .await
}
