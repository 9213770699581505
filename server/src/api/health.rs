//! `GET /api/health`.

use axum::extract::State;
use axum::http::StatusCode;
use axum::Json;
use cabletwin_core::ControllerKind;
use serde::Serialize;
use utoipa::ToSchema;

use super::AppState;
use crate::plant::PlantKind;

/// Health answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct Health {
    /// `ok`, or `fault` (answered 503) when the server is in fault or its
    /// control loop is not alive and on time.
    pub status: &'static str,
    /// Why `fault`, as the state's `fault_reason` says it (null when `ok`).
    pub reason: Option<String>,
    /// `sim` or `udp`.
    pub plant: PlantKind,
    /// Simulated (plant) time, s.
    pub time: f64,
    /// The controllers this server offers (values of `gains.controller`).
    pub controllers: Vec<ControllerKind>,
    /// The Rerun web viewer's page, live on this server's stream
    /// (`--rerun-serve`), or null.
    pub rerun_web_url: Option<String>,
    /// The Rerun gRPC server's proxy URL (`--rerun-serve`; `rerun --connect
    /// URL` opens a native viewer on it), or null.
    pub rerun_grpc_url: Option<String>,
}

/// The server accepts requests, and whether its control loop is well: 503
/// naming the reason when the server is in fault, the control thread
/// panicked or it has stalled (the supervision's verdict, found here even
/// while the loop cannot publish).
#[utoipa::path(get, path = "/api/health", tag = "server",
    responses((status = 200, description = "the server is up and not in fault", body = Health),
        (status = 503, description = "in fault, or the control loop panicked or stalled: `reason` says why", body = Health)))]
pub async fn health(State(app): State<AppState>) -> (StatusCode, Json<Health>) {
    let snapshot = app.snapshot();
    let reason = app
        .services()
        .control
        .timing
        .heartbeat
        .verdict()
        .or(snapshot.fault_reason);
    let code = if reason.is_some() {
        StatusCode::SERVICE_UNAVAILABLE
    } else {
        StatusCode::OK
    };
    (
        code,
        Json(Health {
            status: if reason.is_some() { "fault" } else { "ok" },
            reason: reason.map(|r| r.to_string()),
            plant: app.services().model.plant,
            time: snapshot.time,
            controllers: ControllerKind::ALL.to_vec(),
            rerun_web_url: app.inner.rerun_web_url.clone(),
            rerun_grpc_url: app.inner.rerun_grpc_url.clone(),
        }),
    )
}
