//! What a saved navigator state may hold: the plausible range of every persisted field, checked
//! when a state is loaded (`--state-in`, the `canav run` state directory) and before one is
//! saved, so that a corrupt or hand-edited file is refused with the field named instead of
//! steering the filter (a gyro bias of 1e308 rad/s made every GNSS fix fail the gate), and a
//! saved file always loads back.
//!
//! The ranges are physical, not tuning: far wider than any sensor canav has met, narrow enough
//! that a value outside them can only be corruption. Scale factors use the range the navigator
//! itself accepts on restore ([`SCALE_RANGE`]).
//!
//! Also owns [`nan_as_null`], the JSON form of the magnetometer calibration's "not known" fields
//! (`learned_at_t`, `fit_rms`), which are NaN in memory: JSON has no NaN, so they are written as
//! `null` and read back as NaN.

use super::fos::candidates::Factor;
use super::fusion::drift_model::N_REG;
use super::fusion::{AxisModels, DriftModel, FusionState};
use super::mag::calibration::MagCalibration;
use super::navigator::NavState;

/// Largest |gyro bias| accepted, rad/s (≈ 5.7 °/s; automotive yaw-rate sensors are specified
/// to about ±1 °/s).
pub const MAX_GYRO_BIAS_RPS: f64 = 0.1;
/// Odometer and gyro scale factors, the range [`super::Navigator::restore`] applies.
pub const SCALE_RANGE: std::ops::RangeInclusive<f64> = 0.8..=1.2;
/// Largest 1-sigma of a scale factor.
pub const MAX_SCALE_SIGMA: f64 = 0.5;
/// Largest |GNSS clock offset| (bus time − fix tag), s.
pub const MAX_TIME_OFFSET_S: f64 = 10.0;
/// Largest delay of a FOS term, samples.
pub const MAX_FOS_LAG: usize = 10_000;
/// Inputs of the FOS error model (EKF2's north and east displacement).
pub const FOS_INPUTS: usize = 2;

/// A saved field outside its range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("saved navigator state: {field} = {value} is outside {range}")]
pub struct StateRangeError {
    pub field: String,
    pub value: String,
    pub range: String,
}

fn err(field: &str, value: impl std::fmt::Display, range: &str) -> StateRangeError {
    StateRangeError {
        field: field.to_string(),
        value: value.to_string(),
        range: range.to_string(),
    }
}

fn in_range(field: &str, v: f64, lo: f64, hi: f64, unit: &str) -> Result<(), StateRangeError> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(err(
            field,
            format!("{v:?}"),
            &format!("[{lo:?}, {hi:?}] {unit}"),
        ))
    }
}

fn opt(field: &str, v: Option<f64>, lo: f64, hi: f64, unit: &str) -> Result<(), StateRangeError> {
    v.map_or(Ok(()), |v| in_range(field, v, lo, hi, unit))
}

fn finite(field: &str, v: f64) -> Result<(), StateRangeError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(err(field, format!("{v:?}"), "the finite numbers"))
    }
}

impl NavState {
    /// Checks every field against its range; `prefix` names the engine ("" or "ekf2.").
    pub fn validate_as(&self, prefix: &str) -> Result<(), StateRangeError> {
        let f = |name: &str| format!("{prefix}{name}");
        let (s_lo, s_hi) = (*SCALE_RANGE.start(), *SCALE_RANGE.end());
        let b = MAX_GYRO_BIAS_RPS;
        opt(&f("gyro_bias_rps"), self.gyro_bias_rps, -b, b, "rad/s")?;
        opt(
            &f("gyro_bias_sigma_rps"),
            self.gyro_bias_sigma_rps,
            0.0,
            b,
            "rad/s",
        )?;
        opt(&f("odo_scale"), self.odo_scale, s_lo, s_hi, "")?;
        opt(
            &f("odo_scale_sigma"),
            self.odo_scale_sigma,
            0.0,
            MAX_SCALE_SIGMA,
            "",
        )?;
        opt(&f("gyro_scale"), self.gyro_scale, s_lo, s_hi, "")?;
        opt(
            &f("gyro_scale_sigma"),
            self.gyro_scale_sigma,
            0.0,
            MAX_SCALE_SIGMA,
            "",
        )?;
        let tau = MAX_TIME_OFFSET_S;
        opt(
            &f("gnss_time_offset_s"),
            self.gnss_time_offset_s,
            -tau,
            tau,
            "s",
        )?;
        opt(
            &f("gnss_time_offset_sigma_s"),
            self.gnss_time_offset_sigma_s,
            0.0,
            tau,
            "s",
        )?;
        if let Some(m) = &self.mag_calibration {
            validate_mag(m, &f("mag_calibration."))?;
        }
        Ok(())
    }

    pub fn validate(&self) -> Result<(), StateRangeError> {
        self.validate_as("")
    }
}

fn validate_mag(m: &MagCalibration, p: &str) -> Result<(), StateRangeError> {
    let f = |name: &str| format!("{p}{name}");
    for (k, c) in m.center.iter().enumerate() {
        finite(&f(&format!("center[{k}]")), *c)?;
    }
    for (k, s) in m.half_range.iter().enumerate() {
        if !(s.is_finite() && *s > 0.0) {
            return Err(err(&f(&format!("half_range[{k}]")), s, "(0, ∞)"));
        }
    }
    if !(m.s_z.is_finite() && m.s_z > 0.0) {
        return Err(err(&f("s_z"), m.s_z, "(0, ∞)"));
    }
    let two_pi = std::f64::consts::TAU;
    in_range(
        &f("heading_offset_rad"),
        m.heading_offset_rad,
        -two_pi,
        two_pi,
        "rad",
    )?;
    in_range(
        &f("heading_coverage_deg"),
        m.heading_coverage_deg,
        0.0,
        360.0,
        "°",
    )?;
    // NaN means "not known" for these two (written as null); infinities are corruption.
    if m.learned_at_t.is_infinite() {
        return Err(err(&f("learned_at_t"), m.learned_at_t, "finite or null"));
    }
    if m.fit_rms.is_infinite() || m.fit_rms < 0.0 {
        return Err(err(&f("fit_rms"), m.fit_rms, "[0, ∞) or null"));
    }
    if let Some(w) = m.soft_iron_xy {
        for (k, v) in w.iter().flatten().enumerate() {
            finite(&f(&format!("soft_iron_xy[{}][{}]", k / 2, k % 2)), *v)?;
        }
        let det = w[0][0] * w[1][1] - w[0][1] * w[1][0];
        if det.is_nan() || det <= 0.0 {
            return Err(err(&f("soft_iron_xy determinant"), det, "(0, ∞)"));
        }
    }
    if let Some(check) = &m.axis_check {
        // Diagnostic only, but it must survive JSON: every number in it finite.
        let v = serde_json::to_value(check)
            .map_err(|e| err(&f("axis_check"), e, "serializable values"))?;
        if has_null(&v) {
            return Err(err(
                &f("axis_check"),
                "a non-finite number",
                "finite numbers",
            ));
        }
    }
    Ok(())
}

fn has_null(v: &serde_json::Value) -> bool {
    match v {
        serde_json::Value::Null => true,
        serde_json::Value::Array(a) => a.iter().any(has_null),
        serde_json::Value::Object(o) => o.values().any(has_null),
        _ => false,
    }
}

fn validate_fos(m: &AxisModels) -> Result<(), StateRangeError> {
    let p = "fos_model.";
    let mut max_lag = 0;
    for (a, model) in m.models.iter().enumerate() {
        let f = |name: &str| format!("{p}models[{a}].{name}");
        if model.n_inputs != FOS_INPUTS {
            return Err(err(&f("n_inputs"), model.n_inputs, "{2}"));
        }
        if model.coefs.len() != model.terms.len() {
            return Err(err(
                &f("coefs"),
                format!("{} coefficients", model.coefs.len()),
                &format!("one per term ({})", model.terms.len()),
            ));
        }
        for (k, c) in model.coefs.iter().enumerate() {
            finite(&f(&format!("coefs[{k}]")), *c)?;
        }
        for (k, term) in model.terms.iter().enumerate() {
            for factor in term.factors() {
                let what = f(&format!("terms[{k}]"));
                match *factor {
                    Factor::Input { input, lag } => {
                        if input >= FOS_INPUTS {
                            return Err(err(&what, format!("input {input}"), "inputs 0, 1"));
                        }
                        if lag > MAX_FOS_LAG {
                            return Err(err(&what, format!("lag {lag}"), "lags ≤ 10000"));
                        }
                    }
                    Factor::Output { lag } => {
                        if lag == 0 || lag > MAX_FOS_LAG {
                            return Err(err(&what, format!("output lag {lag}"), "[1, 10000]"));
                        }
                    }
                    Factor::Sin { omega } | Factor::Cos { omega } => finite(&what, omega)?,
                    Factor::Time => {}
                }
            }
        }
        max_lag = max_lag.max(model.max_lag());
    }
    // The outage predictor starts from the seed: it needs one sample more than the longest lag.
    if m.seed.len() <= max_lag {
        return Err(err(
            &format!("{p}seed"),
            format!("{} samples", m.seed.len()),
            &format!("at least {} samples (longest lag + 1)", max_lag + 1),
        ));
    }
    for (k, s) in m.seed.iter().enumerate() {
        for v in [s.t, s.dp_ne_m[0], s.dp_ne_m[1], s.d2_ne_m[0], s.d2_ne_m[1]] {
            finite(&format!("{p}seed[{k}]"), v)?;
        }
    }
    for (name, v) in [
        ("fitted_at", m.fitted_at),
        ("window_span_m[0]", m.window_span_m[0]),
        ("window_span_m[1]", m.window_span_m[1]),
        ("growth_mps", m.growth_mps),
        ("holdout_rms_m", m.holdout_rms_m),
        ("hold_rms_m", m.hold_rms_m),
    ] {
        finite(&format!("{p}{name}"), v)?;
    }
    Ok(())
}

/// The shadow pipeline's drift model: one coefficient per term, each term one undelayed
/// candidate regressor (the only form its predictor evaluates).
fn validate_drift(m: &DriftModel) -> Result<(), StateRangeError> {
    let p = "drift_model.";
    let model = &m.model;
    if model.n_inputs != N_REG {
        return Err(err(
            &format!("{p}model.n_inputs"),
            model.n_inputs,
            &format!("{{{N_REG}}}"),
        ));
    }
    if model.coefs.len() != model.terms.len() {
        return Err(err(
            &format!("{p}model.coefs"),
            format!("{} coefficients", model.coefs.len()),
            &format!("one per term ({})", model.terms.len()),
        ));
    }
    for (k, c) in model.coefs.iter().enumerate() {
        finite(&format!("{p}model.coefs[{k}]"), *c)?;
    }
    for (k, term) in model.terms.iter().enumerate() {
        let ok = matches!(term.factors(), [Factor::Input { input, lag: 0 }] if *input < N_REG);
        if !ok {
            return Err(err(
                &format!("{p}model.terms[{k}]"),
                format!("{:?}", term.factors()),
                "one undelayed candidate input",
            ));
        }
    }
    for (name, v) in [
        ("growth_mps", m.growth_mps),
        ("holdout_rms_m", m.holdout_rms_m),
        ("none_rms_m", m.none_rms_m),
    ] {
        finite(&format!("{p}{name}"), v)?;
    }
    Ok(())
}

impl FusionState {
    /// Checks EKF1's and EKF2's fields and the FOS models (see the module documentation).
    pub fn validate(&self) -> Result<(), StateRangeError> {
        self.ekf1.validate()?;
        if let Some(e2) = &self.ekf2 {
            e2.validate_as("ekf2.")?;
        }
        if let Some(m) = &self.fos_model {
            validate_fos(m)?;
        }
        if let Some(m) = &self.drift_model {
            validate_drift(m)?;
        }
        Ok(())
    }
}

/// Serde for an `f64` whose NaN means "not known": NaN ⇄ JSON `null`, numbers as numbers.
pub mod nan_as_null {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if v.is_nan() {
            s.serialize_none()
        } else {
            s.serialize_f64(*v)
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn learned() -> NavState {
        NavState {
            gyro_bias_rps: Some(-2.5e-4),
            gyro_bias_sigma_rps: Some(1e-5),
            odo_scale: Some(1.013),
            odo_scale_sigma: Some(4e-4),
            gyro_scale: Some(0.998),
            gyro_scale_sigma: Some(1e-3),
            mag_calibration: Some(MagCalibration::default()),
            gnss_time_offset_s: Some(-0.12),
            gnss_time_offset_sigma_s: Some(0.004),
        }
    }

    #[test]
    fn a_huge_gyro_bias_is_refused_with_its_field() {
        let mut st = learned();
        st.gyro_bias_rps = Some(1e308);
        let e = st.validate().unwrap_err();
        assert_eq!(e.field, "gyro_bias_rps");
        assert!(e.to_string().contains("1e308"), "{e}");
        st.gyro_bias_rps = Some(f64::NAN);
        assert_eq!(st.validate().unwrap_err().field, "gyro_bias_rps");
        let mut f = FusionState {
            ekf1: learned(),
            ekf2: Some(learned()),
            fos_model: None,
            drift_model: None,
        };
        f.ekf2.as_mut().unwrap().odo_scale = Some(3.0);
        assert_eq!(f.validate().unwrap_err().field, "ekf2.odo_scale");
    }

    #[test]
    fn a_nan_calibration_field_round_trips_as_null() {
        // The default calibration's `learned_at_t` and `fit_rms` are NaN ("not known"); they
        // used to be written as null and then refused by the reader.
        let st = learned();
        let text = serde_json::to_string(&st).unwrap();
        assert!(text.contains("\"learned_at_t\":null"), "{text}");
        let back: NavState = serde_json::from_str(&text).unwrap();
        back.validate().unwrap();
        let cal = back.mag_calibration.as_ref().unwrap();
        assert!(cal.learned_at_t.is_nan() && cal.fit_rms.is_nan());
        assert_eq!(serde_json::to_string(&back).unwrap(), text);
    }

    #[test]
    fn an_unusable_calibration_is_refused() {
        for (field, edit) in [
            ("mag_calibration.center[1]", 0usize),
            ("mag_calibration.half_range[0]", 1),
            ("mag_calibration.s_z", 2),
            ("mag_calibration.soft_iron_xy determinant", 3),
            ("mag_calibration.learned_at_t", 4),
        ] {
            let mut st = learned();
            let cal = st.mag_calibration.as_mut().unwrap();
            match edit {
                0 => cal.center[1] = f64::NAN,
                1 => cal.half_range[0] = 0.0,
                2 => cal.s_z = f64::INFINITY,
                3 => cal.soft_iron_xy = Some([[1.0, 0.0], [0.0, -1.0]]),
                _ => cal.learned_at_t = f64::INFINITY,
            }
            assert_eq!(st.validate().unwrap_err().field, field);
        }
    }

    #[test]
    fn a_fos_model_the_predictor_cannot_run_is_refused() {
        use crate::nav::fos::candidates::Term;
        use crate::nav::fos::FosModel;
        use crate::nav::fusion::Sample;
        let sample = Sample {
            t: 1.0,
            dp_ne_m: [0.5, -0.25],
            d2_ne_m: [10.0, 1.0],
        };
        let model = |input: usize, lag: usize| {
            FosModel::new(
                vec![Term::product(vec![Factor::Input { input, lag }])],
                vec![0.01],
                2,
            )
        };
        let axis = |input, lag, seed: usize| AxisModels {
            models: [model(input, lag), model(0, 1)],
            fitted_at: 100.0,
            seed: vec![sample; seed],
            window_span_m: [1.0, 1.0],
            growth_mps: 0.01,
            holdout_rms_m: 0.2,
            hold_rms_m: 0.3,
        };
        let st = |m| FusionState {
            ekf1: learned(),
            ekf2: None,
            fos_model: Some(m),
            drift_model: None,
        };
        st(axis(1, 2, 3)).validate().unwrap();
        // Input 5 of a 2-input model, and a seed too short for lag 2: both would index out of
        // bounds in the outage predictor.
        assert_eq!(
            st(axis(5, 2, 3)).validate().unwrap_err().field,
            "fos_model.models[0].terms[0]"
        );
        assert_eq!(
            st(axis(1, 2, 2)).validate().unwrap_err().field,
            "fos_model.seed"
        );
        assert_eq!(
            st(axis(1, 2, 0)).validate().unwrap_err().field,
            "fos_model.seed"
        );
    }

    fn in_range(lo: f64, hi: f64) -> impl Strategy<Value = Option<f64>> {
        proptest::option::of(lo..=hi)
    }

    prop_compose! {
        fn calibration()(
            center in proptest::array::uniform3(-1e4f64..1e4),
            half_range in proptest::array::uniform2(1e-3f64..1e4),
            w in proptest::option::of(proptest::array::uniform2(0.1f64..10.0)),
            s_z in 1e-3f64..1e4,
            heading_offset_rad in -6.0f64..6.0,
            heading_coverage_deg in 0.0f64..=360.0,
            samples in any::<u64>(),
            learned_at_t in proptest::option::of(0.0f64..2e9),
            fit_rms in proptest::option::of(0.0f64..1.0),
        ) -> MagCalibration {
            MagCalibration {
                center,
                half_range,
                soft_iron_xy: w.map(|[a, b]| [[a, 0.01], [-0.01, b]]),
                s_z,
                heading_offset_rad,
                heading_coverage_deg,
                samples,
                learned_at_t: learned_at_t.unwrap_or(f64::NAN),
                fit_rms: fit_rms.unwrap_or(f64::NAN),
                ..MagCalibration::default()
            }
        }
    }

    prop_compose! {
        fn nav_state()(
            gyro_bias_rps in in_range(-MAX_GYRO_BIAS_RPS, MAX_GYRO_BIAS_RPS),
            gyro_bias_sigma_rps in in_range(0.0, MAX_GYRO_BIAS_RPS),
            odo_scale in in_range(0.8, 1.2),
            odo_scale_sigma in in_range(0.0, MAX_SCALE_SIGMA),
            gyro_scale in in_range(0.8, 1.2),
            gyro_scale_sigma in in_range(0.0, MAX_SCALE_SIGMA),
            mag_calibration in proptest::option::of(calibration()),
            gnss_time_offset_s in in_range(-MAX_TIME_OFFSET_S, MAX_TIME_OFFSET_S),
            gnss_time_offset_sigma_s in in_range(0.0, MAX_TIME_OFFSET_S),
        ) -> NavState {
            NavState {
                gyro_bias_rps,
                gyro_bias_sigma_rps,
                odo_scale,
                odo_scale_sigma,
                gyro_scale,
                gyro_scale_sigma,
                mag_calibration,
                gnss_time_offset_s,
                gnss_time_offset_sigma_s,
            }
        }
    }

    proptest! {
        /// Any state within the ranges saves, loads back bit for bit (NaN as NaN) and
        /// validates again: what canav writes, canav reads.
        #[test]
        fn every_valid_state_round_trips_exactly(a in nav_state(), b in proptest::option::of(nav_state())) {
            let st = FusionState {
                ekf1: a,
                ekf2: b,
                fos_model: None,
                drift_model: None,
            };
            prop_assert!(st.validate().is_ok(), "{:?}", st.validate());
            let text = serde_json::to_string_pretty(&st).unwrap();
            let back: FusionState = serde_json::from_str(&text).unwrap();
            prop_assert!(back.validate().is_ok());
            // Bitwise: compare the debug images (NaN prints as NaN, -0.0 as -0.0).
            prop_assert_eq!(format!("{back:?}"), format!("{st:?}"));
        }
    }
}
