//! The control law of the paper's figure 5 without the estimator: the
//! geometric (or flat) feed-forward, the pendulum damping and the position
//! loop superposed, with the integrator gate, the friction feed-forward and
//! the dither.

use super::*;

/// The control law without the estimator: feed-forward, damping and position
/// loop, with the bumpless-transfer offset. Cloned at a gains change so the old
/// and the new law can both be evaluated once.
#[derive(Debug, Clone)]
pub(super) struct Law {
    pub(super) ff: GeometricFeedForward,
    pub(super) flat: Option<FlatFeedForward>,
    pub(super) damping: PendulumDamping,
    pub(super) position: PositionLoop,
    /// Online estimate of the end effector's masses, where on.
    pub(super) mass: Option<MassEstimator>,
    pub(super) damping_on: bool,
    pub(super) friction_ff: f64,
    pub(super) integral_band: f64,
    /// The dither's amplitude (N), frequency (Hz) and whether it is
    /// vertical ([`crate::config::gains::Gains::dither_vertical`]).
    pub(super) dither: (f64, f64, bool),
    pub(super) ticks: u64,
    pub(super) rest_time: f64,
    pub(super) geometry: CableGeometry,
    /// The drives' lag the flat feed-forward leads, s: the model's
    /// `force_lag` `τ` (a drive of lag `τ` commanded `F + τ Ḟ` gives `F` on
    /// time), or with `lead_hold` the lag of a command held over the
    /// period ([`lead_of`]).
    pub(super) lead: f64,
}

impl Law {
    pub(super) fn step(
        &mut self,
        est: &Estimate,
        w: &RefSample,
        crackle: &Vector3<f64>,
        bump: &Vector3<f64>,
        dt: f64,
    ) -> (position::PositionOutput, AxisReference, DampingOutput) {
        // Integrator gate: the reference at rest and the reflector settled near
        // it, or at rest for a second already (a stuck winch may hold the
        // error outside the band: that is what the integrators are for).
        let at_rest = w.vel.norm() < 1e-9 && w.acc.norm() < 1e-9;
        self.rest_time = if at_rest { self.rest_time + dt } else { 0.0 };
        let gate = at_rest
            && ((w.pos - est.reflector).norm() < self.integral_band
                || self.rest_time > INTEGRAL_DELAY);
        // The vertical axis has no pendulum mode (the rod is rigid along
        // it), so its integrators always run: they carry a wrong model mass.
        let open = if gate { 1.0 } else { 0.0 };
        let mask = Vector3::new(open, open, 1.0);
        // Without damping the horizontal reflector integrals hold their value:
        // an integral through an undamped pendulum is unstable.
        let ff_mask = if self.damping_on {
            mask
        } else {
            Vector3::new(0.0, 0.0, 1.0)
        };
        if let Some(m) = &self.mass {
            // The estimate is of the whole end effector; the flat law
            // compensates the pendulum's reaction and inverts m1 alone.
            let law_mass = match self.flat.as_mut() {
                Some(f) => {
                    f.m2 = m.reflector_mass();
                    m.mass() - m.reflector_mass()
                }
                None => m.mass(),
            };
            self.position.mass = law_mass;
            self.damping.mass = law_mass;
        }
        let geometric = self.ff.step(w, &est.reflector, &ff_mask, dt);
        // The flat controller: the connection point's reference and the
        // planned pendulum from the flatness map, the pendulum's reaction
        // compensated; where the map is singular, the geometric one holds.
        let unit = self.geometry.unit_matrix(&est.connection_point);
        let (cp, planned, reaction) = match self.flat.map(|f| f.eval(w, crackle)) {
            Some(Ok(r)) => {
                let (e, _, _) = crate::plant::rod_direction(est.theta, est.phi);
                let cp = AxisReference {
                    pos: r.connection_point.pos + self.ff.correction(),
                    ..r.connection_point
                };
                let lead = if self.lead > 0.0 {
                    self.lead_force(&r, &unit, &est.connection_point)
                } else {
                    Vector3::zeros()
                };
                (cp, r.angles, lead - e * r.rod_force)
            }
            _ => (geometric, (0.0, 0.0, 0.0, 0.0), Vector3::zeros()),
        };
        let d = self.damping.step(
            &DampingInput {
                theta: est.theta - planned.0,
                phi: est.phi - planned.1,
                theta_dot: est.theta_dot - planned.2,
                phi_dot: est.phi_dot - planned.3,
                pos_error: est.connection_point - cp.pos,
                vel_error: est.connection_point_velocity - cp.vel,
                track_offset: at_rest,
            },
            dt,
        );
        let d = if self.damping_on {
            d
        } else {
            DampingOutput::default()
        };
        let axis = AxisReference {
            pos: cp.pos,
            vel: cp.vel + d.vel,
            acc: cp.acc + d.acc,
        };
        // Coulomb friction feed-forward on the planned cable speed: paying out
        // (ℓ̇ > 0) the friction adds to the tension, so command less.
        let mut offset = *bump;
        if self.friction_ff > 0.0 {
            let ldot = -(unit.transpose() * cp.vel);
            offset -= ldot.map(|v| self.friction_ff * (v / 1e-4).tanh());
        }
        let (amp, hz, vertical) = self.dither;
        if amp > 0.0 {
            let phase = 2.0 * std::f64::consts::PI * hz * dt * self.ticks as f64;
            let (s, c) = phase.sin_cos();
            // The vertical one's forces are solved for only where it is
            // asked for.
            match vertical.then(|| vertical_dither(&unit)).flatten() {
                // In phase, each cable as it holds the weight: a vertical
                // net force.
                Some(g) => offset += g * (amp * s),
                _ => {
                    // Cables at 0°, 120°, 240° of phase: one sin_cos and the
                    // angle addition formulas.
                    let (s120, c120) = (0.75f64.sqrt(), -0.5);
                    offset[0] += amp * s;
                    offset[1] += amp * (s * c120 + c * s120);
                    offset[2] += amp * (s * c120 - c * s120);
                }
            }
        }
        self.ticks += 1;
        let out = self.position.step_at(
            &PositionInput {
                position: est.connection_point,
                velocity: est.connection_point_velocity,
                reference: axis,
                extra: reaction,
                force_offset: offset,
                integrate: mask,
            },
            unit,
            dt,
        );
        if let Some(m) = self.mass.as_mut() {
            // Held at rest and settled (the integrators' turn) and while the
            // applied force is not the commanded one.
            let update = !gate && !out.saturated && !out.singular;
            // The flat plan's relative acceleration of the reflector.
            let relative = self.flat.is_some().then(|| w.acc - cp.acc);
            m.step(
                &est.connection_point_velocity,
                &out.unit,
                &out.forces,
                relative.as_ref(),
                update,
                dt,
            );
        }
        (out, axis, d)
    }
}

impl Law {
    /// The Cartesian force at the connection point `y` (cable directions
    /// `unit`) whose cable forces are `τ ḟ`, the planned cable forces' rate
    /// over the drives' lag `τ`: with `f = U⁻¹ F`, `ḟ = U⁻¹ (Ḟ − U̇ f)`, the
    /// planned force `F` and its rate from the flat map
    /// ([`FlatReference::cable_force`]), `U̇` the directions' turn at the
    /// planned velocity (`u̇_i = −(I − u_i u_iᵀ) ẏ / ℓ_i`). Added to the
    /// force the position loop solves for, it makes the command `f + τ ḟ`.
    fn lead_force(
        &self,
        r: &super::flat::FlatReference,
        unit: &nalgebra::Matrix3<f64>,
        y: &Vector3<f64>,
    ) -> Vector3<f64> {
        let (f, fd) = r.cable_force(self.position.mass, self.ff.g);
        let Some(forces) = CableGeometry::solve_unit(unit, &f) else {
            return Vector3::zeros();
        };
        let v = r.connection_point.vel;
        let cables = self.geometry.cable_vectors(y);
        let mut turn = Vector3::zeros();
        for (i, d) in cables.iter().enumerate() {
            let u = unit.column(i).into_owned();
            let ud = -(v - u * u.dot(&v)) / d.norm();
            turn += ud * forces[i];
        }
        (fd - turn) * self.lead
    }

    /// The reflector carries `delta` kg more (see [`Controller::carry`]).
    pub(super) fn carry(&mut self, delta: f64) {
        match self.flat.as_mut() {
            // The flat law inverts `m1` alone and compensates the pendulum's
            // reaction, which grows with `m2`.
            Some(f) => f.m2 += delta,
            None => {
                self.position.mass += delta;
                self.damping.mass += delta;
            }
        }
        if let Some(m) = self.mass.as_mut() {
            m.shift(delta);
        }
    }
}

/// The cable forces of a vertical dither of unit amplitude at cable
/// directions `unit`: the forces whose net force is vertical
/// (`U⁻¹ ẑ`), scaled so that the largest is 1 (no cable gets more than
/// the dither's amplitude, which the force margin bounds,
/// [`crate::config::Config::check_gains`]). `None` where a cable would
/// get less than a third of it, would have to push, or `U` is singular:
/// the turning dither serves there.
pub(super) fn vertical_dither(unit: &nalgebra::Matrix3<f64>) -> Option<Vector3<f64>> {
    let g = CableGeometry::solve_unit(unit, &Vector3::z())?;
    let most = g.max();
    (most > 0.0 && g.min() > most / 3.0).then(|| g / most)
}

/// The lead the flat law gives the drives' lag `tau` at the control period
/// `dt`: `tau` itself, or with `hold` the lag of a command held over the
/// period, `dt / (1 − e^(−dt/tau))` (≈ `tau + dt/2`): under a held command
/// `u` the drive goes from `F0` to `u + (F0 − u) e^(−dt/tau)`, which is the
/// planned `F0 + dt Ḟ` for `u = F0 + Ḟ dt / (1 − e^(−dt/tau))`.
pub(super) fn lead_of(tau: f64, dt: f64, hold: bool) -> f64 {
    if hold && tau > 0.0 && dt > 0.0 {
        dt / -(-dt / tau).exp_m1()
    } else {
        tau
    }
}
