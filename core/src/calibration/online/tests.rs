//! The on-line estimate against known solutions: rest readings made from
//! a known cell (the connection point the cables put under the model,
//! found by Gauss–Newton from the true lengths; the reflector where the
//! trackers put it), and what the estimate must make of them. The closed
//! loop's runs are the experiment's (`crate::experiments::online`).

use super::*;

/// Where the cables put the connection point under the model's pulleys
/// and zeros when the true ones read `lengths`.
fn cables_point(model: &Config, lengths: [f64; 3], guess: Vector3<f64>) -> Vector3<f64> {
    let p = model.pulley_vectors();
    let mut r = guess;
    for _ in 0..20 {
        let mut j = nalgebra::Matrix3::zeros();
        let mut f = Vector3::zeros();
        for i in 0..3 {
            let d = r - p[i];
            let n = d.norm();
            f[i] = n + model.cable_offsets[i] - lengths[i];
            j.set_row(i, &(d / n).transpose());
        }
        r -= j.lu().solve(&f).unwrap();
    }
    r
}

/// The samples of a rest of 2 s at `c` (the true connection point) on the
/// plant `truth` seen through the model `model`, at 100 Hz from `t0`.
fn rest(model: &Config, truth: &Config, c: Vector3<f64>, t0: f64) -> Vec<Sample> {
    let p = truth.pulley_vectors();
    let lengths = [0, 1, 2].map(|i| (p[i] - c).norm() + truth.cable_offsets[i]);
    let r1 = cables_point(model, lengths, c);
    (0..200)
        .map(|k| Sample {
            time: t0 + 0.01 * f64::from(k),
            connection_point: r1,
            reflector: c - Vector3::new(0.0, 0.0, model.l),
            rests: true,
            full: true,
        })
        .collect()
}

/// Rest spots of the connection point spread over the workspace.
fn spots() -> Vec<Vector3<f64>> {
    [
        [0.0, 0.0, 1.0],
        [0.3, -0.2, 1.05],
        [-0.2, 0.2, 0.9],
        [0.25, 0.25, 1.1],
        [-0.3, -0.25, 0.95],
    ]
    .map(Vector3::from)
    .to_vec()
}

fn feed(est: &mut OnlineGeometry, model: &Config, truth: &Config, rounds: usize) -> f64 {
    let mut t = 1.0;
    for _ in 0..rounds {
        for c in spots() {
            for s in rest(model, truth, c, t) {
                est.observe(&s);
            }
            // Moving between spots: the rest is broken.
            est.observe(&Sample {
                rests: false,
                ..rest(model, truth, c, t + 2.0)[0]
            });
            t += 3.0;
        }
    }
    t
}

#[test]
fn a_correct_cell_is_neither_flagged_nor_moved() {
    let cfg = Config::default();
    let mut est = OnlineGeometry::new(&cfg);
    feed(&mut est, &cfg, &cfg, 4);
    let e = est.estimate();
    assert!(e.readings >= 20, "{e:?}");
    assert!(!e.flagged && !e.proposal, "{e:?}");
    for p in &e.parameters {
        assert!((p.identified - p.model).abs() < 1e-9, "{p:?}");
    }
}

#[test]
fn a_moved_pulley_is_flagged_and_the_proposal_predicts_what_the_cables_read() {
    let model = Config::default();
    let mut truth = model.clone();
    truth.pulleys[1][1] += 3.5e-4;
    truth.pulleys[1][2] -= 3.5e-4;
    truth.cable_offsets[2] += 2e-4;
    let mut est = OnlineGeometry::new(&model);
    feed(&mut est, &model, &truth, 4);
    let e = est.estimate();
    assert!(e.flagged && e.proposal, "{e:?}");
    assert!(e.reason.as_deref().unwrap().contains("apply"), "{e:?}");
    // The cables untouched keep their values; the proposal reads what the
    // moved cell's encoders read at every spot, within a micrometre.
    let proposed = est.proposed(&model).unwrap();
    for (name, p) in e.parameters.iter().map(|p| (&p.name, p)) {
        if name.starts_with("pulleys[0]") || name == "cable_offsets[0]" {
            assert!((p.identified - p.model).abs() < 1e-6, "{p:?}");
        }
        assert!(p.sigma > 0.0 && p.sigma <= PRIOR_M + 1e-12, "{p:?}");
    }
    for c in spots() {
        for i in 0..3 {
            let read = (truth.pulley_vectors()[i] - c).norm() + truth.cable_offsets[i];
            let predicted = (proposed.pulley_vectors()[i] - c).norm() + proposed.cable_offsets[i];
            assert!(
                (read - predicted).abs() < 1e-6,
                "cable {i} at {c:?}: {read} vs {predicted}"
            );
        }
    }
    // Rebased on the proposal, the same cell is not flagged again.
    est.rebase(&proposed, 100.0);
    feed(&mut est, &proposed, &truth, 2);
    let again = est.estimate();
    assert!(!again.flagged && !again.proposal, "{again:?}");
}

#[test]
fn what_is_not_at_rest_with_every_sensor_or_not_finite_is_not_read() {
    let cfg = Config::default();
    let mut truth = cfg.clone();
    truth.cable_offsets[0] += 1e-3;
    let mut est = OnlineGeometry::new(&cfg);
    let samples = rest(&cfg, &truth, spots()[1], 1.0);
    for s in &samples {
        assert!(!est.observe(&Sample { full: false, ..*s }));
        assert!(!est.observe(&Sample { rests: false, ..*s }));
        let mut nan = *s;
        nan.connection_point.x = f64::NAN;
        assert!(!est.observe(&nan));
    }
    assert_eq!(est.estimate().readings, 0);
    // The same samples at rest with every sensor: readings, and a 1 mm
    // zero error flagged after three of them.
    let taken = samples.iter().filter(|s| est.observe(s)).count();
    assert!(taken >= 1, "{taken}");
    let mut t = 3.0;
    while est.estimate().readings < 3 {
        for s in rest(&cfg, &truth, spots()[1], t) {
            est.observe(&s);
        }
        t += 2.0;
    }
    assert!(est.estimate().flagged);
}
