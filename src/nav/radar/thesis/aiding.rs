//! The thesis method behind the radar interface (`--radar-method thesis`): each cycle goes to
//! [`ThesisRadar`] with the navigator's state, and its outage position fixes become
//! [`RadarAid::Position`] updates (Table 4.1 step 3c).

use super::{HostState, ThesisConfig, ThesisRadar};
use crate::nav::radar::{
    RadarAid, RadarAiding, RadarConfig, RadarContext, RadarMethod, RadarMethodReport,
};
use crate::nav::RadarTarget;

/// [`ThesisRadar`] as a [`RadarAiding`] method.
#[derive(Debug, Clone)]
pub struct ThesisAiding {
    inner: ThesisRadar,
}

impl ThesisAiding {
    /// The radar's body offset ΔP^b comes from the profile's mounting when it gives one (a
    /// profile without mounting leaves the thesis's measured [0.005, 1.82, 0.01] m).
    pub fn new(cfg: &RadarConfig) -> Self {
        let mut t: ThesisConfig = cfg.thesis;
        if cfg.mount_forward_m != 0.0 || cfg.mount_right_m != 0.0 {
            t.lever_arm_m[0] = cfg.mount_right_m;
            t.lever_arm_m[1] = cfg.mount_forward_m;
        }
        Self {
            inner: ThesisRadar::new(t),
        }
    }
}

impl RadarAiding for ThesisAiding {
    fn method(&self) -> RadarMethod {
        RadarMethod::Thesis
    }

    fn cycle(&mut self, targets: &[RadarTarget], ctx: &RadarContext, out: &mut Vec<RadarAid>) {
        let host = HostState {
            lat_rad: ctx.lat_rad,
            lon_rad: ctx.lon_rad,
            height_m: ctx.height_m,
            azimuth_rad: ctx.azimuth_rad,
            pitch_rad: ctx.pitch_rad,
            roll_rad: ctx.roll_rad,
            speed_mps: ctx.speed_mps,
            yaw_rate_rps: ctx.yaw_rate_rps,
            gnss_valid: ctx.gnss_valid,
        };
        if let Some(f) = self.inner.cycle(ctx.t, targets, &host) {
            out.push(RadarAid::Position {
                t: f.t,
                lat_deg: f.lat_deg,
                lon_deg: f.lon_deg,
                sigma_h_m: f.sigma_h_m,
            });
        }
    }

    fn report(&self) -> RadarMethodReport {
        let s = self.inner.stats();
        let mut r = RadarMethodReport {
            method: RadarMethod::Thesis.as_str(),
            ..Default::default()
        };
        for (k, v) in [
            ("cycles", s.cycles),
            ("targets", s.targets),
            ("clutter_removed", s.clutter_removed),
            ("jumps_removed", s.jumps_removed),
            ("lead_cycles", s.lead_cycles),
            ("no_lead_cycles", s.no_lead_cycles),
            ("outage_cycles", s.outage_cycles),
            ("position_fixes", s.fixes),
        ] {
            r.counters.insert(k, v);
        }
        let g = self.inner.gap_model();
        r.estimates.insert("time_gap_s", g.time_gap_s);
        r.estimates.insert("standstill_gap_m", g.standstill_gap_m);
        r
    }

    fn box_clone(&self) -> Box<dyn RadarAiding> {
        Box::new(self.clone())
    }
}

#[cfg(test)]
mod tests {
    use crate::nav::config::NavConfig;
    use crate::nav::radar::thesis::dead_reckoning::AzimuthSource;
    use crate::nav::radar::thesis::separation::SeparationModel;
    use crate::nav::radar::{new_aiding, RadarMethod};

    #[test]
    fn nav_config_selects_the_thesis_method_and_its_literal_options() {
        let c = NavConfig::from_toml(
            "system = \"rad-riss-gnss\"\n[radar]\nmethod = \"thesis\"\n[radar.thesis]\n\
             separation = \"literal\"\nazimuth = \"gyro\"\ncalibrate_gap = false\n\
             [radar.thesis.gap]\ntime_gap_s = 1.5\n",
        )
        .expect("thesis options parse");
        assert_eq!(c.radar.thesis.separation, SeparationModel::Literal);
        assert_eq!(c.radar.thesis.azimuth, AzimuthSource::Gyro);
        assert_eq!(c.radar.thesis.gap.time_gap_s, 1.5);
        assert!(!c.radar.thesis.calibrate_gap);
        let a = new_aiding(&c.radar).expect("thesis method builds");
        assert_eq!(a.method(), RadarMethod::Thesis);
        assert_eq!(a.report().estimates["time_gap_s"], 1.5);
        // Bad values are refused with the parameter's name.
        let mut bad = c.radar;
        bad.thesis.gap.time_gap_s = 0.0;
        let e = new_aiding(&bad).map(|_| ()).unwrap_err().to_string();
        assert!(e.contains("time_gap_s"), "{e}");
        assert!(NavConfig::from_toml("[radar.thesis]\nseparation = \"sideways\"\n").is_err());
    }
}
