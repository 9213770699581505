//! The model in use as the API shows it (`GET /api/config`, a calibration's
//! `apply`).

use serde_json::Value;

use crate::plant::PlantKind;

/// The config as `GET /api/config` shows it.
pub fn config_json(cfg: &crate::model::Config, plant: PlantKind) -> Value {
    let mut v = serde_json::to_value(cfg).unwrap_or_default();
    if let Some(o) = v.as_object_mut() {
        o.remove("plant");
        if plant == PlantKind::Sim {
            o.insert("plant".into(), super::sim_plant::plant_json(cfg));
        }
    }
    v
}
