//! `GET /api/health`.

use axum::extract::State;
use axum::Json;
use cabletwin_core::ControllerKind;
use serde::Serialize;
use utoipa::ToSchema;

use super::AppState;
use crate::plant::PlantKind;

/// Health answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct Health {
    /// Always `ok` when the server answers.
    pub status: &'static str,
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

/// The server accepts requests.
#[utoipa::path(get, path = "/api/health", tag = "server",
    responses((status = 200, description = "the server is up", body = Health)))]
pub async fn health(State(app): State<AppState>) -> Json<Health> {
    Json(Health {
        status: "ok",
        plant: app.services().model.plant,
        time: app.snapshot().time,
        controllers: ControllerKind::ALL.to_vec(),
        rerun_web_url: app.inner.rerun_web_url.clone(),
        rerun_grpc_url: app.inner.rerun_grpc_url.clone(),
    })
}
