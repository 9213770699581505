//! `cabletwin calibrate` as a user runs it: the built binary against a
//! config whose simulated plant differs from its model, the calibrated
//! config it writes loaded back, and bad input refused without a file.

use std::path::PathBuf;
use std::process::Command;

use cabletwin_core::config::Config;

use crate::BIN;

/// A fresh folder of this test's own.
fn folder(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("cabletwin-cli-cal-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The built-in robot's pulleys, every coordinate 3 mm off (alternating
/// signs).
fn moved_pulleys() -> [[f64; 3]; 3] {
    let mut p = Config::default().pulleys;
    for (i, q) in p.iter_mut().enumerate() {
        for (k, c) in q.iter_mut().enumerate() {
            *c += if (i * 3 + k) % 2 == 0 { 3e-3 } else { -3e-3 };
        }
    }
    p
}

#[test]
fn a_cell_whose_pulleys_are_3mm_off_is_calibrated_and_the_config_written() {
    let dir = folder("ok");
    let truth = moved_pulleys();
    let cfg = dir.join("cell.toml");
    std::fs::write(&cfg, format!("[plant]\npulleys = {truth:?}\n")).unwrap();
    let out = dir.join("calibrated.toml");
    let began = std::time::Instant::now();
    let run = Command::new(BIN)
        .args(["calibrate", "--config"])
        .arg(&cfg)
        .args(["--poses", "8", "--json", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stderr}");
    eprintln!(
        "calibrate --poses 8: {:.1} s wall",
        began.elapsed().as_secs_f64()
    );
    let result: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
    let params = result["parameters"].as_array().unwrap();
    assert_eq!(params.len(), 15, "every parameter: {result}");
    for (i, row) in truth.iter().enumerate() {
        for (k, want) in row.iter().enumerate() {
            let name = format!("pulleys[{i}][{k}]");
            let p = params.iter().find(|p| p["name"] == name.as_str()).unwrap();
            let err = p["identified"].as_f64().unwrap() - want;
            assert!(err.abs() < 0.5e-3, "{name}: {err:e} m off the plant");
        }
    }
    assert!(result["residual_rms_after"]["cables_m"].as_f64().unwrap() < 1e-4);
    // The file loads with the config loader (which validates), holds the
    // identified pulleys in the model and the plant's in [plant].
    let text = std::fs::read_to_string(&out).unwrap();
    let back = Config::from_toml_str(&text).unwrap();
    let plant = back.plant().pulleys;
    for ((model, plant), want) in back
        .pulleys
        .iter()
        .flatten()
        .zip(plant.iter().flatten())
        .zip(truth.iter().flatten())
    {
        assert!((model - want).abs() < 0.5e-3, "{model} vs {want}");
        assert!((plant - want).abs() < 1e-12, "{plant} vs {want}");
    }
    let files: Vec<_> = std::fs::read_dir(&dir).unwrap().collect();
    assert_eq!(files.len(), 2, "no temporary file left: {files:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_input_is_refused_naming_what_is_wrong_and_writes_nothing() {
    let dir = folder("bad");
    let out = dir.join("never.toml");
    for (args, names) in [
        (vec!["--poses", "3"], "poses"),
        (vec!["--parameters", "pulleys,rod"], "rod"),
        (
            vec!["--plant", "udp://cell-a"],
            "calibrate --plant udp://cell-a: not HOST:PORT",
        ),
        (
            vec!["--plant", "tcp://127.0.0.1:9"],
            "expected `sim` or `udp://HOST:PORT`",
        ),
        // Nothing answers there: the loop faults, the calibration never starts.
        (
            vec!["--plant", "udp://127.0.0.1:9"],
            "udp://127.0.0.1:9 sends no valid sensor frames",
        ),
    ] {
        let run = Command::new(BIN)
            .arg("calibrate")
            .args(&args)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert!(!run.status.success(), "{args:?} succeeded");
        assert!(stderr.contains(names), "{args:?}: {stderr}");
        assert!(!out.exists(), "{args:?} wrote {}", out.display());
    }
    let missing = dir.join("no/such/folder.toml");
    let run = Command::new(BIN)
        .args(["calibrate", "--out"])
        .arg(&missing)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success());
    assert!(
        stderr.contains("--out") && stderr.contains("does not exist"),
        "{stderr}"
    );
    assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0);
    std::fs::remove_dir_all(&dir).unwrap();
}
