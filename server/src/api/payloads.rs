//! `GET /api/payloads`: the cell's payloads, where each rests or which one
//! the gripper holds.

use axum::extract::State;
use axum::Json;
use serde::Serialize;
use utoipa::ToSchema;

use super::error::ApiError;
use super::AppState;
use crate::sync::Locked;

/// One payload of the cell.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct PayloadView {
    /// Its name (config `[[payloads]]`, or the built-in cell's `a`, `b`, `c`).
    pub name: String,
    /// Mass, kg.
    pub mass: f64,
    /// Where it rests, or the (estimated) reflector's position while held, m.
    pub position: [f64; 3],
    /// The gripper holds it.
    pub held: bool,
}

/// The cell's payloads.
#[utoipa::path(get, path = "/api/payloads", tag = "robot",
    responses((status = 200, description = "every payload of the cell", body = [PayloadView])))]
pub async fn payloads(State(app): State<AppState>) -> Result<Json<Vec<PayloadView>>, ApiError> {
    let reflector = app.snapshot().reflector;
    let book = app.services().goals.book.locked();
    let Some(cell) = book.cell() else {
        return Ok(Json(Vec::new()));
    };
    Ok(Json(
        cell.names
            .iter()
            .enumerate()
            .map(|(i, name)| {
                let held = cell.layout.held() == Some(i);
                PayloadView {
                    name: name.clone(),
                    mass: cell.masses[i],
                    position: if held {
                        reflector
                    } else {
                        cell.layout.rest(i).into()
                    },
                    held,
                }
            })
            .collect(),
    ))
}
