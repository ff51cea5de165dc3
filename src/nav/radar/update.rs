//! EKF measurement models of the radar aids (spec §3.5 extended; sign convention of §3.1:
//! δz = x_RISS − x_meas, δx = estimate − truth).
//!
//! - Speed: the RISS forward speed v_od against the radar's. Extended model: v_est =
//!   v_true(1 + δk), so δz = v_od·δk; thesis model: the speed along the body axis of the
//!   velocity errors, δz = cos p (sin A δv_E + cos A δv_N) + sin p δv_U.
//! - Yaw rate: ω_c = g(ω_z − b_z), so δω_c = −δb_z + ω_c δs_g.
//! - Heading change over [t0, t1]: the RISS azimuth change minus the radar's is the integral of
//!   the gyro error over the window, Δt·δb_z + ΔA·δs_g + w (dA/dt ≈ −ω_c), where w is the
//!   azimuth random walk of the window (the gyro's white noise and, on a quantized yaw rate,
//!   its quantization error: variance q·Δt with q the filter's effective ARW²). w is in the
//!   innovation, and it is also in the current azimuth error: δA(t1) = δA(t0) + Δt·δb_z +
//!   ΔA·δs_g + w. So the update carries the cross-covariance Cov(δx(t1), w) = q·Δt·Φ(t1, t_mid)
//!   e_A (azimuth, and through the heading the position rows) — it corrects the azimuth the
//!   gyro lost during the window, not only the bias and scale. The RAV4's quantized yaw rate
//!   has q·Δt = (0.056°)² per second (effective ARW 9.7e-4 rad/√s, measured on the real
//!   drive against comma's reference as well), larger than its bias uncertainty over a
//!   second, so without this term the landmarks could not stop the heading random walk. The
//!   windows must not overlap (one w per window): the landmark tracker chains them.
//!
//! Position aids reuse the navigator's generic position update.

use nalgebra::{SMatrix, SVector};

use crate::nav::earth;
use crate::nav::ekf::{f_matrix, idx, Ekf, ErrorModel, StateMat, StateVec, UpdateOutcome, N};
use crate::nav::riss::RissState;

/// Speed update at the mechanized state `s` of the measurement epoch.
///
/// The radar speed's error is mostly its scale error, constant over minutes, which a white
/// measurement model would average away; so the update is applied only where it is more
/// precise than the filter's own speed (H P Hᵀ > R: odometer scale not yet learned, wheels
/// slipping or stale), and otherwise refused as [`UpdateOutcome::Invalid`] (not informative).
/// Measured on the real RAV4 drive: with the wheel scale learned from 15 s of GNSS, feeding
/// every radar speed in doubled the along-track error of 30 s outages (2.4 m vs 0.7 m RMS).
pub fn speed(ekf: &mut Ekf, s: &RissState, v_mps: f64, var: f64, gate: f64) -> UpdateOutcome {
    if !(v_mps.is_finite() && var.is_finite() && var > 0.0) {
        return UpdateOutcome::Invalid;
    }
    let mut h = SMatrix::<f64, 1, N>::zeros();
    match ekf.model() {
        ErrorModel::Extended => h[(0, idx::SCALE)] = s.v_od,
        ErrorModel::Thesis9 => {
            let (sa, ca) = s.azimuth_rad.sin_cos();
            let (sp, cp) = s.pitch_rad.sin_cos();
            h[(0, idx::VE)] = sa * cp;
            h[(0, idx::VN)] = ca * cp;
            h[(0, idx::VU)] = sp;
        }
    }
    let hph = (h * ekf.p() * h.transpose())[(0, 0)];
    if hph.is_nan() || hph <= var {
        return UpdateOutcome::Invalid;
    }
    let dz = SVector::<f64, 1>::new(s.v_od - v_mps);
    ekf.update(&dz, &h, &SMatrix::<f64, 1, 1>::new(var), gate)
}

/// Yaw-rate update; `gyro_var` is the variance of the gyro's own noise in one sample.
pub fn yaw_rate(
    ekf: &mut Ekf,
    s: &RissState,
    w_rps: f64,
    var: f64,
    gyro_var: f64,
    gate: f64,
) -> UpdateOutcome {
    if !(w_rps.is_finite() && var.is_finite() && var > 0.0 && gyro_var >= 0.0) {
        return UpdateOutcome::Invalid;
    }
    let mut h = SMatrix::<f64, 1, N>::zeros();
    h[(0, idx::BZ)] = -1.0;
    h[(0, idx::GSCALE)] = s.yaw_rate_corr_rps;
    let dz = SVector::<f64, 1>::new(s.yaw_rate_corr_rps - w_rps);
    ekf.update(&dz, &h, &SMatrix::<f64, 1, 1>::new(var + gyro_var), gate)
}

/// Heading-change update between the mechanized states `s0` (t0) and `s1` (t1); `arw` is the
/// filter's azimuth random-walk density, rad/√s (module doc: its window increment is both in
/// the innovation and in the current azimuth error).
#[allow(clippy::too_many_arguments)]
pub fn heading_change(
    ekf: &mut Ekf,
    s0: &RissState,
    s1: &RissState,
    dt: f64,
    d_azimuth_rad: f64,
    var: f64,
    arw_rad_per_sqrt_s: f64,
    gate: f64,
) -> UpdateOutcome {
    if !(d_azimuth_rad.is_finite()
        && var.is_finite()
        && var > 0.0
        && dt > 0.0
        && arw_rad_per_sqrt_s.is_finite())
    {
        return UpdateOutcome::Invalid;
    }
    let da_riss = earth::wrap_pi(s1.azimuth_rad - s0.azimuth_rad);
    let mut h = SMatrix::<f64, 1, N>::zeros();
    h[(0, idx::BZ)] = dt;
    h[(0, idx::GSCALE)] = da_riss;
    let dz = earth::wrap_pi(da_riss - d_azimuth_rad);
    let q_w = arw_rad_per_sqrt_s.powi(2) * dt;
    // Cov(δx(t1), w): the random walk entered the azimuth around the window's middle and the
    // position since. Never more than the filter's own azimuth variance (an update inside the
    // window, e.g. a magnetic azimuth, already took part of w out).
    let mut g = StateVec::zeros();
    g[idx::AZ] = 1.0;
    let f: StateMat = f_matrix(s1, ekf.model(), ekf.noise());
    let g = g + f * g * (0.5 * dt);
    let c_w = q_w.min(ekf.p()[(idx::AZ, idx::AZ)].max(0.0));
    let mut c_w_vec = g * c_w;
    for i in (0..N).filter(|&i| ekf.frozen()[i]) {
        c_w_vec[i] = 0.0;
    }
    correlated_update(ekf, dz, &h, var + q_w, &c_w_vec, gate)
}

/// Scalar update z = H δx + v where the noise v (variance `r`) is correlated with the state:
/// Cov(δx, v) = `c`. Optimal gain K = (P Hᵀ + c) / S, S = H P Hᵀ + r + 2 H c; P ← P − K S Kᵀ.
fn correlated_update(
    ekf: &mut Ekf,
    dz: f64,
    h: &SMatrix<f64, 1, N>,
    r: f64,
    c: &StateVec,
    gate: f64,
) -> UpdateOutcome {
    if !(dz.is_finite()
        && r.is_finite()
        && h.iter().all(|v| v.is_finite())
        && c.iter().all(|v| v.is_finite()))
    {
        return UpdateOutcome::Invalid;
    }
    let frozen = *ekf.frozen();
    let (x, p) = ekf.state_mut();
    let y = dz - (h * *x)[(0, 0)];
    let pht: StateVec = *p * h.transpose();
    let cross = pht + c;
    let s = (h * pht)[(0, 0)] + r + 2.0 * (h * c)[(0, 0)];
    if !(s.is_finite() && s > 0.0) {
        return UpdateOutcome::Invalid;
    }
    let nis = y * y / s;
    if gate > 0.0 && nis > gate {
        return UpdateOutcome::Rejected { nis };
    }
    let k = cross / s;
    *x += k * y;
    *p -= k * k.transpose() * s;
    let pt = p.transpose();
    *p = (*p + pt) * 0.5;
    for i in (0..N).filter(|&i| frozen[i]) {
        for j in 0..N {
            p[(i, j)] = 0.0;
            p[(j, i)] = 0.0;
        }
    }
    UpdateOutcome::Accepted { nis }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nav::ekf::ProcessNoise;

    fn ekf() -> Ekf {
        let mut p0 = [1e-6; N];
        p0[idx::BZ] = (0.1f64.to_radians()).powi(2);
        p0[idx::SCALE] = 1e-4;
        p0[idx::GSCALE] = 1e-4;
        Ekf::new(ErrorModel::Extended, ProcessNoise::default(), &p0)
    }

    #[test]
    fn speed_too_high_in_riss_means_positive_scale_error() {
        let mut f = ekf();
        let s = RissState {
            v_od: 20.2,
            ..RissState::default()
        };
        // The mechanization reads 1 % high: δk = +0.01 (estimate − truth).
        let o = speed(&mut f, &s, 20.0, 1e-6, 0.0);
        assert!(matches!(o, UpdateOutcome::Accepted { .. }));
        assert!(
            (f.estimate()[idx::SCALE] - 0.01).abs() < 5e-4,
            "{}",
            f.estimate()[idx::SCALE]
        );
        // Now the scale is known to 0.005 %: a radar speed of 0.05 m/s is not informative.
        let o = speed(&mut f, &s, 20.0, 0.05f64.powi(2), 0.0);
        assert_eq!(o, UpdateOutcome::Invalid);
    }

    #[test]
    fn heading_change_observes_bias_with_the_feedback_sign() {
        // The corrected gyro reads 0.05°/s too far left: b_est too small by 0.05°/s, so
        // δb_z = b_est − b_true = −0.05°/s. Over 2 s the RISS turns 0.1° further left
        // (azimuth decreases 0.1° more than the radar's).
        let mut f = ekf();
        let b = 0.05f64.to_radians();
        let s0 = RissState::default();
        let s1 = RissState {
            azimuth_rad: earth::wrap_2pi(-2.0 * b),
            ..RissState::default()
        };
        let o = heading_change(&mut f, &s0, &s1, 2.0, 0.0, 1e-12, 0.0, 0.0);
        assert!(matches!(o, UpdateOutcome::Accepted { .. }));
        assert!(
            (f.estimate()[idx::BZ] + b).abs() < 0.05 * b,
            "{} vs {}",
            f.estimate()[idx::BZ],
            -b
        );
    }

    #[test]
    fn nonfinite_inputs_are_invalid_not_panics() {
        let mut f = ekf();
        let s = RissState::default();
        assert_eq!(
            speed(&mut f, &s, f64::NAN, 1.0, 0.0),
            UpdateOutcome::Invalid
        );
        assert_eq!(
            yaw_rate(&mut f, &s, 0.0, -1.0, 0.0, 0.0),
            UpdateOutcome::Invalid
        );
        assert_eq!(
            heading_change(&mut f, &s, &s, 0.0, 0.0, 1.0, 0.0, 0.0),
            UpdateOutcome::Invalid
        );
    }
}
