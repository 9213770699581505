//! `cabletwin calibrate`: a calibration of the config's model against its
//! simulated plant, in simulated time (core's
//! [`cabletwin_core::calibration::run::calibrate`]), printed as a table or
//! as the result's JSON, and the calibrated config written as TOML
//! ([`CalibrationResult::applied_to`]: the identified values in the model,
//! the simulated plant pinned in `[plant]`). See docs/calibration.md.
//!
//! Everything that can be checked before the calibration runs is checked
//! first (the poses, the parameters, the file to write); a calibration that
//! fails writes nothing, and the file is written whole or not at all (a
//! temporary file beside it, renamed).

use std::path::{Path, PathBuf};

use crate::sync::Locked;
use cabletwin_core::calibration::{
    run, CalibrationError, CalibrationResult, Group, Groups, Request, POSES_MAX, POSES_MIN,
};
use cabletwin_core::config::{Config, ConfigError};

/// What `cabletwin calibrate` is asked for.
#[derive(Debug, Clone)]
pub struct CalibrateOptions {
    /// The model, with its simulated plant (`[plant]`).
    pub config: Config,
    /// Rest poses, [`POSES_MIN`] to [`POSES_MAX`].
    pub poses: usize,
    /// What to identify (none given: every group).
    pub parameters: Vec<Group>,
    /// Where the calibrated config goes.
    pub out: PathBuf,
}

/// Why `cabletwin calibrate` wrote nothing.
#[derive(Debug, thiserror::Error)]
pub enum CalibrateError {
    /// A request the calibration refuses, naming the option.
    #[error("calibrate --{option}: {message}")]
    Invalid {
        /// The option: `poses`, `parameters`.
        option: &'static str,
        /// What is wrong.
        message: String,
    },
    /// The file to write.
    #[error("calibrate --out {path}: {message}")]
    Out {
        /// The path given.
        path: String,
        /// What is wrong.
        message: String,
    },
    /// The calibration ran and failed (a pose never still, the fit).
    #[error("calibrate: {0}")]
    Failed(CalibrationError),
    /// The calibrated config does not load back (a bug: reported, not written).
    #[error("calibrate: the calibrated config does not load back: {0}")]
    RoundTrip(ConfigError),
}

/// The names `--parameters` takes, as the API spells them.
pub const PARAMETER_NAMES: [&str; 4] = ["pulleys", "cable_offsets", "l", "masses"];

/// One `--parameters` name: `pulleys`, `cable_offsets`, `l` or `masses`.
pub fn parse_parameter(name: &str) -> Result<Group, String> {
    serde_json::from_value(serde_json::Value::String(name.trim().to_string())).map_err(|_| {
        format!(
            "unknown parameter `{name}`: expected one of {}",
            PARAMETER_NAMES.join(", ")
        )
    })
}

/// The request of `opts`, checked (the error names the option).
pub fn request(opts: &CalibrateOptions) -> Result<Request, CalibrateError> {
    if !(POSES_MIN..=POSES_MAX).contains(&opts.poses) {
        return Err(CalibrateError::Invalid {
            option: "poses",
            message: format!(
                "`poses` must be {POSES_MIN} to {POSES_MAX}, got {}",
                opts.poses
            ),
        });
    }
    let groups = if opts.parameters.is_empty() {
        Groups::ALL
    } else {
        Groups::of(&opts.parameters)
    };
    Ok(Request {
        poses: opts.poses,
        groups,
        region: None,
    })
}

fn out_error(path: &Path, message: impl Into<String>) -> CalibrateError {
    CalibrateError::Out {
        path: path.display().to_string(),
        message: message.into(),
    }
}

/// Whether `path` can be written, before the calibration runs: not a
/// folder, in a folder that exists, and not read-only.
pub fn check_out(path: &Path) -> Result<(), CalibrateError> {
    if path.as_os_str().is_empty() {
        return Err(out_error(path, "no file name"));
    }
    if path.is_dir() {
        return Err(out_error(path, "is a folder, not a file"));
    }
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    if !dir.is_dir() {
        return Err(out_error(
            path,
            format!("the folder {} does not exist", dir.display()),
        ));
    }
    if let Ok(m) = std::fs::metadata(path) {
        if m.permissions().readonly() {
            return Err(out_error(path, "the file is read-only"));
        }
    }
    Ok(())
}

/// The calibrated config of `result` on `cfg` as TOML, checked to load
/// back with the config loader ([`Config::from_toml_str`], which
/// validates).
pub fn calibrated_toml(
    cfg: &Config,
    result: &CalibrationResult,
    poses: usize,
) -> Result<String, CalibrateError> {
    let applied = result.applied_to(cfg);
    let body = toml::to_string(&applied).map_err(|e| {
        CalibrateError::RoundTrip(ConfigError::Parse(format!("cannot write it as TOML: {e}")))
    })?;
    let text = format!(
        "# The model calibrated by `cabletwin calibrate` ({poses} poses, {:.1} s simulated):\n\
         # the identified values in the model, the simulated plant's truth in [plant].\n{body}",
        result.duration_s
    );
    Config::from_toml_str(&text).map_err(CalibrateError::RoundTrip)?;
    Ok(text)
}

/// Writes `text` to `path` whole: a temporary file beside it, renamed.
pub fn write_whole(path: &Path, text: &str) -> Result<(), CalibrateError> {
    let name = path
        .file_name()
        .ok_or_else(|| out_error(path, "no file name"))?;
    let tmp = path.with_file_name(format!(
        ".{}.tmp-{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    std::fs::write(&tmp, text)
        .and_then(|()| std::fs::rename(&tmp, path))
        .map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            out_error(path, format!("cannot write it: {e}"))
        })
}

/// Runs `cabletwin calibrate`: checks the request and the file, calibrates
/// on the simulated plant in simulated time, writes the calibrated config.
/// Nothing is written unless every step succeeded.
pub fn calibrate(opts: &CalibrateOptions) -> Result<CalibrationResult, CalibrateError> {
    calibrate_with(opts, run::calibrate)
}

/// [`calibrate`] against the plant behind `udp://addr` (hardware or
/// `cabletwin emulate`), in real time: the server's own path (the control
/// loop on its thread, the goals thread running the poses, as `POST
/// /api/calibration` does), no HTTP. The calibrated config is the model's
/// with the identified values, without `[plant]` (unused on hardware).
///
/// `key`: the plant link's pre-shared key (`--plant-key`); none: loopback
/// only.
pub fn calibrate_udp(
    opts: &CalibrateOptions,
    addr: std::net::SocketAddr,
    key: Option<&crate::plant::auth::Key>,
) -> Result<CalibrationResult, CalibrateError> {
    let mut cfg = opts.config.clone();
    cfg.plant = None;
    let opts = CalibrateOptions {
        config: cfg,
        ..opts.clone()
    };
    calibrate_with(&opts, |cfg, req| over_udp(cfg, req, addr, key))
}

/// The calibration of [`calibrate_udp`], on the server's runtime.
fn over_udp(
    cfg: &Config,
    req: &Request,
    addr: std::net::SocketAddr,
    key: Option<&crate::plant::auth::Key>,
) -> Result<CalibrationResult, CalibrationError> {
    use crate::calibration::CalibrationStatus;
    let failed = |what: &str, e: &dyn std::fmt::Display| {
        CalibrationError::Measurement(format!("{what}: {e}"))
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| failed("the async runtime", &e))?;
    let twin = crate::twin::Twin::start(crate::twin::TwinOptions {
        config: cfg
            .clone()
            .validated()
            .map_err(|e| failed("the config", &e))?,
        plant: crate::twin::PlantChoice::Udp(addr),
        speed: 1.0,
        token: None,
        viewer_token: None,
        journal: crate::twin::JournalAt::Memory,
        access: Default::default(),
        rerun: Default::default(),
        // No spinning core: a calibration needs no microsecond jitter, and
        // on a small machine running `cabletwin emulate` beside it a
        // spinning real-time thread starves the plant's own.
        spin: false,
        rt_strict: false,
        web_dir: None,
        plant_key: key.cloned(),
        debug_hooks: false,
    })
    .map_err(|e| failed(&format!("the control loop on udp://{addr}"), &e))?;
    let app = twin.app();
    let body = serde_json::json!({
        "poses": req.poses,
        "parameters": req.groups.names(),
        "region": req.region,
    });
    let result = rt.block_on(async {
        // The estimator settles on the plant's first readings.
        tokio::time::sleep(std::time::Duration::from_secs_f64(run::HOLD_BEFORE_S)).await;
        if app.snapshot().mode == crate::runtime::snapshot::Mode::Fault {
            return Err(CalibrationError::Measurement(format!(
                "udp://{addr} sends no valid sensor frames"
            )));
        }
        let checked = crate::ops::calibration::parse(body)
            .map_err(|e| failed("the calibration", &e.message))?;
        let started = crate::ops::calibration::start(app.services(), checked)
            .await
            .map_err(|e| failed("the calibration", &e.message))?;
        let mut last_pose = usize::MAX;
        loop {
            let view = app
                .services()
                .calibrations
                .locked()
                .get(started.id)
                .cloned();
            let Some(v) = view else {
                return Err(CalibrationError::Measurement(
                    "the calibration vanished".into(),
                ));
            };
            if v.pose != last_pose {
                last_pose = v.pose;
                tracing::info!("calibration: pose {} of {}", v.pose, v.poses);
            }
            match v.status {
                CalibrationStatus::Running => {
                    tokio::time::sleep(std::time::Duration::from_millis(200)).await
                }
                CalibrationStatus::Succeeded => {
                    return v
                        .result
                        .ok_or_else(|| CalibrationError::Fit("succeeded without a result".into()))
                }
                _ => {
                    let mut why = v.reason.unwrap_or_else(|| "aborted".into());
                    if let Some(f) = app.snapshot().fault_reason {
                        why = format!("{why}: {f}");
                    }
                    return Err(CalibrationError::Measurement(why));
                }
            }
        }
    });
    twin.shutdown();
    result
}

/// [`calibrate`] with the calibration `measure` runs.
fn calibrate_with(
    opts: &CalibrateOptions,
    measure: impl FnOnce(&Config, &Request) -> Result<CalibrationResult, CalibrationError>,
) -> Result<CalibrationResult, CalibrateError> {
    let req = request(opts)?;
    check_out(&opts.out)?;
    let result = measure(&opts.config, &req).map_err(|e| match e {
        CalibrationError::Invalid { field, message } => CalibrateError::Invalid {
            option: if field == "parameters" {
                "parameters"
            } else {
                "poses"
            },
            message: format!("`{field}`: {message}"),
        },
        e => CalibrateError::Failed(e),
    })?;
    let text = calibrated_toml(&opts.config, &result, opts.poses)?;
    write_whole(&opts.out, &text)?;
    Ok(result)
}

/// A length in µm, a mass in g, as the table prints them.
fn scaled(name: &str, v: f64) -> (f64, &'static str) {
    if name == "m1" || name == "m2" {
        (v * 1e3, "g")
    } else {
        (v * 1e6, "µm")
    }
}

/// The table `cabletwin calibrate` prints for `result`.
pub fn table(result: &CalibrationResult, out: &Path) -> String {
    let mut t = format!(
        "calibrate: {} readings (the poses, then the rest after the swings), {:.1} s simulated\n",
        result.poses_m.len(),
        result.duration_s
    );
    t += &format!(
        "  {:<18} {:>14} {:>14} {:>12} {:>12}\n",
        "parameter", "model", "identified", "change", "sigma"
    );
    for p in &result.parameters {
        let (d, unit) = scaled(&p.name, p.identified - p.model);
        let (s, _) = scaled(&p.name, p.sigma);
        t += &format!(
            "  {:<18} {:>14.6} {:>14.6} {:>9.1} {unit:<2} {:>9.2} {unit}\n",
            p.name, p.model, p.identified, d, s
        );
    }
    let (b, a) = (result.residual_rms_before, result.residual_rms_after);
    t += &format!(
        "  residual RMS before: cables {:.2} µm, trackers {:.2} µm\n",
        b.cables_m * 1e6,
        b.trackers_m * 1e6
    );
    t += &format!(
        "  residual RMS after:  cables {:.2} µm, trackers {:.2} µm\n",
        a.cables_m * 1e6,
        a.trackers_m * 1e6
    );
    t += &format!("  condition number: {:.1}\n", result.condition_number);
    if result.unidentifiable.is_empty() {
        t += "  unidentifiable: none\n";
    } else {
        t += "  unidentifiable (kept at the model's values):\n";
        for u in &result.unidentifiable {
            t += &format!("    {u}\n");
        }
    }
    t += &format!("  wrote {}\n", out.display());
    t
}

#[cfg(test)]
mod tests {
    use super::*;
    use cabletwin_core::calibration::{ParameterResult, Residuals};
    use cabletwin_core::config::PlantTable;

    fn result(parameters: Vec<ParameterResult>) -> CalibrationResult {
        let r = Residuals {
            cables_m: 1e-3,
            trackers_m: 1e-3,
        };
        CalibrationResult {
            parameters,
            residual_rms_before: r,
            residual_rms_after: r,
            condition_number: 10.0,
            unidentifiable: Vec::new(),
            duration_s: 90.0,
            poses_m: vec![[0.0, 0.0, 0.7]; 8],
        }
    }

    fn param(name: &str, model: f64, identified: f64) -> ParameterResult {
        ParameterResult {
            name: name.into(),
            model,
            identified,
            sigma: 1e-5,
        }
    }

    /// The calibrated config written as TOML loads back with the config
    /// loader, validates, and is the model with the identified values and
    /// the plant it was calibrated against.
    #[test]
    fn the_written_config_loads_back_as_the_calibrated_model() {
        let base = Config::default();
        let mut truth = base.pulleys;
        truth[1][2] += 3e-3;
        let cfg = Config {
            plant: Some(PlantTable {
                pulleys: Some(truth),
                l: Some(0.305),
                cable_offsets: Some([1e-3, 0.0, -2e-3]),
                ..Default::default()
            }),
            ..base.clone()
        };
        let r = result(vec![
            param("pulleys[1][2]", base.pulleys[1][2], truth[1][2] + 1e-6),
            param("l", base.l, 0.305),
            param("cable_offsets[2]", 0.0, -2e-3),
            param("m2", base.m2, 0.21),
        ]);
        let text = calibrated_toml(&cfg, &r, 8).unwrap();
        let back = Config::from_toml_str(&text).unwrap();
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.abs().max(1.0);
        assert!(close(back.pulleys[1][2], truth[1][2] + 1e-6));
        assert!(close(back.l, 0.305) && close(back.m2, 0.21));
        assert!(close(back.cable_offsets[2], -2e-3));
        assert!(
            close(back.pulleys[0][1], base.pulleys[0][1]),
            "not asked for"
        );
        let p = back.plant();
        assert!(close(p.pulleys[1][2], truth[1][2]) && close(p.l, 0.305));
        assert!(close(p.m2, base.m2), "the plant keeps its mass");
        assert_eq!(p.cable_offsets, [1e-3, 0.0, -2e-3]);
        // Everything else is the config's.
        assert_eq!(
            (back.seed, back.disturbance, back.controller, back.trackers),
            (cfg.seed, cfg.disturbance, cfg.controller, cfg.trackers)
        );
    }

    #[test]
    fn parameters_are_the_apis_names() {
        assert_eq!(parse_parameter("pulleys"), Ok(Group::Pulleys));
        assert_eq!(parse_parameter("cable_offsets"), Ok(Group::CableOffsets));
        assert_eq!(parse_parameter("l"), Ok(Group::L));
        assert_eq!(parse_parameter("masses"), Ok(Group::Masses));
        let e = parse_parameter("rod").unwrap_err();
        assert!(e.contains("`rod`") && e.contains("cable_offsets"), "{e}");
    }

    #[test]
    fn a_bad_request_or_file_is_refused_before_anything_runs() {
        let dir = std::env::temp_dir().join(format!("cabletwin-cal-unit-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let opts = |poses, out: PathBuf| CalibrateOptions {
            config: Config::default(),
            poses,
            parameters: Vec::new(),
            out,
        };
        for poses in [5, 101] {
            let e = calibrate(&opts(poses, dir.join("a.toml"))).unwrap_err();
            assert!(e.to_string().contains("--poses") && e.to_string().contains("`poses`"));
        }
        let e = calibrate(&opts(8, dir.join("missing/a.toml"))).unwrap_err();
        assert!(matches!(e, CalibrateError::Out { .. }), "{e}");
        assert!(e.to_string().contains("does not exist"), "{e}");
        let e = calibrate(&opts(8, dir.clone())).unwrap_err();
        assert!(e.to_string().contains("folder"), "{e}");
        assert_eq!(
            std::fs::read_dir(&dir).unwrap().count(),
            0,
            "nothing written"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
