//! Intelligent driver model and the kinematic helpers the rules share.

use crate::params::DriverParams;

/// IDM's free-road term a_max (1 - (v / v_des)^δ), the acceleration without a leader. SUMO's
/// `carFollowModel="IDM"` computes exactly this (sumo-behaviour-notes §1).
pub fn idm_free(p: &DriverParams, v: f64, v_des: f64) -> f64 {
    let free = if v_des > 0.0 {
        (v.max(0.0) / v_des).powf(p.delta)
    } else {
        1.0
    };
    p.a_max * (1.0 - free)
}

/// IDM acceleration behind a leader at bumper gap `gap` moving at `v_lead`, or IDM's free-road
/// term without one. Clamped to [-d_max, a_max]; a non-positive gap brakes at -d_max.
pub fn idm_accel(p: &DriverParams, v: f64, v_des: f64, leader: Option<(f64, f64)>) -> f64 {
    let a = match leader {
        None => idm_free(p, v, v_des),
        Some((gap, _)) if gap <= 0.0 => -p.d_max,
        Some((gap, v_lead)) => {
            let dv = v - v_lead;
            let s_star = (p.s_min + v * p.headway + v * dv / (2.0 * (p.a_max * p.b_comf).sqrt()))
                .max(p.s_min);
            idm_free(p, v, v_des) - p.a_max * (s_star / gap).powi(2)
        }
    };
    a.clamp(-p.d_max, p.a_max)
}

/// A vehicle slower than this (m/s) within this distance (m) of its stop point holds its brake.
const HOLD_SPEED: f64 = 0.1;
const HOLD_TOLERANCE: f64 = 0.05;

/// IDM braking towards a standing obstacle `dist` metres ahead of the front bumper, keeping
/// `stop_margin` to it; a (nearly) standing vehicle at its stop point holds its brake.
pub fn stop_accel(p: &DriverParams, v: f64, dist: f64) -> f64 {
    // At the stop point: hold the brake (no creeping forward by rounding or noise).
    if dist <= 0.0 || (v <= HOLD_SPEED && dist <= p.stop_margin + HOLD_TOLERANCE) {
        return -p.d_max;
    }
    let s_star = p.stop_margin + v * p.headway + v * v / (2.0 * (p.a_max * p.b_comf).sqrt());
    (idm_free(p, v, p.v_des) - p.a_max * (s_star / dist).powi(2)).clamp(-p.d_max, p.a_max)
}

/// Time to cover `dist` starting at speed `v` with constant acceleration `a` up to `v_max`.
/// Infinite for a standing vehicle that is not accelerating.
pub fn ttc_with_accel(dist: f64, v: f64, a: f64, v_max: f64) -> f64 {
    if dist <= 0.0 {
        return 0.0;
    }
    let v = v.max(0.0);
    if a <= 0.0 {
        return if v > 0.0 { dist / v } else { f64::INFINITY };
    }
    let v_max = v_max.max(v);
    let t_cap = (v_max - v) / a;
    let d_cap = v * t_cap + 0.5 * a * t_cap * t_cap;
    if dist <= d_cap {
        ((v * v + 2.0 * a * dist).sqrt() - v) / a
    } else {
        t_cap + (dist - d_cap) / v_max
    }
}

/// One kinematic step, SUMO's default Euler update: v' = clamp(v + a·dt, 0, v_max), s' = s + v'·dt.
pub fn advance(s: f64, v: f64, a: f64, dt: f64, v_max: f64) -> (f64, f64) {
    let v = (v + a * dt).clamp(0.0, v_max);
    (s + v * dt, v)
}

/// Whether the behaviour noise applies to a car: not while it holds its brake at standstill
/// (otherwise the noise makes stopped cars creep into crossings).
pub fn noise_applies(speed: f64, accel: f64) -> bool {
    !(speed <= 0.0 && accel <= 0.0)
}
