//! The setpoint limiter of one actuator: every command it emits respects the
//! stroke, velocity and acceleration limits together, for any input
//! sequence (NaN included), and it can always still stop inside the stroke.
//!
//! Pure and allocation-free: one call per tick.

/// Limits of one actuator (from `rig/shaker-4post.toml`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Half stroke: |position| ≤ stroke, m.
    pub stroke_m: f64,
    pub max_velocity_m_s: f64,
    pub max_accel_m_s2: f64,
}

/// One limited command.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Command {
    pub pos_m: f64,
    pub vel_m_s: f64,
    pub accel_m_s2: f64,
    /// The target had to be altered (clamped, slowed or replaced).
    pub limited: bool,
}

/// The limiter state: the last command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limiter {
    pub limits: Limits,
    dt_s: f64,
    pos: f64,
    vel: f64,
    /// The previous (sanitised) target, for the target's own velocity.
    prev_target: Option<f64>,
}

impl Limiter {
    pub fn new(limits: Limits, dt_s: f64) -> Self {
        Self { limits, dt_s, pos: 0.0, vel: 0.0, prev_target: None }
    }

    pub fn position_m(&self) -> f64 {
        self.pos
    }

    pub fn velocity_m_s(&self) -> f64 {
        self.vel
    }

    /// The next command toward `target_m` (a non-finite target means "hold
    /// and stop": it is replaced by the current position).
    ///
    /// Acceleration is chosen so the position reaches the target without
    /// overshoot where possible, then clipped so that (1) |a| ≤ a_max,
    /// (2) |v| ≤ v_max, and (3) the actuator can still brake to rest before
    /// either end of the stroke (|v| ≤ about √(2·a_max·distance to the end)).
    pub fn step(&mut self, target_m: f64) -> Command {
        let l = self.limits;
        let dt = self.dt_s;
        let mut limited = false;
        let mut target = target_m;
        if !target.is_finite() {
            target = self.pos;
            limited = true;
        }
        if target.abs() > l.stroke_m {
            target = target.clamp(-l.stroke_m, l.stroke_m);
            limited = true;
        }
        // The fastest speed from which braking at a_max, one tick at a
        // time, still stops within `d` (the discrete form of √(2·a·d): the
        // ticks cover a·dt²·n(n+1)/2 while v falls from n·a·dt to 0).
        let stop_speed = |d: f64| {
            let adt = l.max_accel_m_s2 * dt;
            adt * ((0.25 + 2.0 * d.max(0.0) / (adt * dt)).sqrt() - 0.5)
        };
        // Follow the target's own velocity (a moving target is tracked
        // without lag) and close the remaining error no faster than one
        // could still brake to rest relative to the target.
        let v_ref = match self.prev_target {
            Some(prev) if target_m.is_finite() => (target - prev) / dt,
            _ => 0.0,
        };
        self.prev_target = Some(target);
        let err = target - v_ref * dt - self.pos;
        let v_brake = err.signum() * stop_speed(err.abs()).min(err.abs() / dt);
        let mut v_want = (v_ref + v_brake).clamp(-l.max_velocity_m_s, l.max_velocity_m_s);
        // Stopping distance to each stroke end.
        let to_top = (l.stroke_m - self.pos).max(0.0);
        let to_bottom = (self.pos + l.stroke_m).max(0.0);
        v_want = v_want.min(stop_speed(to_top)).max(-stop_speed(to_bottom));
        let a_max = l.max_accel_m_s2;
        let mut a = ((v_want - self.vel) / dt).clamp(-a_max, a_max);
        let mut v = self.vel + a * dt;
        if v.abs() > l.max_velocity_m_s {
            v = v.clamp(-l.max_velocity_m_s, l.max_velocity_m_s);
            a = (v - self.vel) / dt;
        }
        let mut p = self.pos + v * dt;
        if p.abs() > l.stroke_m {
            // Only reachable through rounding: land on the end, at rest.
            p = p.clamp(-l.stroke_m, l.stroke_m);
            v = (p - self.pos) / dt;
            a = (v - self.vel) / dt;
            limited = true;
        }
        limited |= (p - target).abs() > 1e-9;
        self.pos = p;
        self.vel = v;
        Command { pos_m: p, vel_m_s: v, accel_m_s2: a, limited }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn limits() -> Limits {
        Limits { stroke_m: 0.1, max_velocity_m_s: 1.0, max_accel_m_s2: 40.0 }
    }

    #[test]
    fn follows_a_slow_sine_closely() {
        let mut l = Limiter::new(limits(), 1e-3);
        let mut worst = 0.0f64;
        for k in 0..5000 {
            let t = k as f64 * 1e-3;
            let target = 0.02 * (2.0 * std::f64::consts::PI * 1.0 * t).sin();
            let c = l.step(target);
            if k > 500 {
                worst = worst.max((c.pos_m - target).abs());
            }
        }
        assert!(worst < 1e-3, "tracking error {worst}");
    }

    #[test]
    fn a_step_becomes_a_ramp() {
        let mut l = Limiter::new(limits(), 1e-3);
        let c = l.step(0.08);
        assert!(c.pos_m < 1e-4 && c.limited, "{c:?}");
        let mut last = c;
        for _ in 0..2000 {
            last = l.step(0.08);
        }
        assert!((last.pos_m - 0.08).abs() < 1e-6 && last.vel_m_s.abs() < 1e-6);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]
        /// For any input sequence, NaN and infinities included, every step
        /// respects stroke, velocity and acceleration, consistently.
        #[test]
        fn never_exceeds_a_limit(targets in proptest::collection::vec(prop_oneof![
            -1.0f64..1.0, Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY), -0.1f64..0.1], 1..400)) {
            let lim = limits();
            let dt = 1e-3;
            let mut l = Limiter::new(lim, dt);
            let (mut p0, mut v0) = (0.0, 0.0);
            for t in targets {
                let c = l.step(t);
                prop_assert!(c.pos_m.is_finite() && c.vel_m_s.is_finite() && c.accel_m_s2.is_finite());
                prop_assert!(c.pos_m.abs() <= lim.stroke_m + 1e-12, "stroke {c:?}");
                prop_assert!(c.vel_m_s.abs() <= lim.max_velocity_m_s + 1e-9, "velocity {c:?}");
                prop_assert!(c.accel_m_s2.abs() <= lim.max_accel_m_s2 * (1.0 + 1e-9) + 1e-9, "accel {c:?}");
                // Consistency: the step really is v·dt and v really changed by a·dt.
                prop_assert!((c.pos_m - p0 - c.vel_m_s * dt).abs() < 1e-12);
                prop_assert!((c.vel_m_s - v0 - c.accel_m_s2 * dt).abs() < 1e-9);
                p0 = c.pos_m;
                v0 = c.vel_m_s;
            }
        }
    }
}
