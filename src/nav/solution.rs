//! The navigator's output.

use serde::{Deserialize, Serialize};

/// Which source is currently constraining the solution.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum NavMode {
    /// Not initialized yet (no valid GNSS fix while moving).
    Init,
    Gnss,
    DeadReckoning,
    Radar,
    Fos,
}

impl NavMode {
    pub fn as_str(self) -> &'static str {
        match self {
            NavMode::Init => "init",
            NavMode::Gnss => "gnss",
            NavMode::DeadReckoning => "dead-reckoning",
            NavMode::Radar => "radar",
            NavMode::Fos => "fos",
        }
    }
}

/// The integrated systems of the thesis (spec §1.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SystemKind {
    RissGnss,
    MagRissGnss,
    RadRissGnss,
    MagRadRissGnss,
    FosRadRissGnss,
}

impl SystemKind {
    pub fn as_str(self) -> &'static str {
        match self {
            SystemKind::RissGnss => "riss-gnss",
            SystemKind::MagRissGnss => "mag-riss-gnss",
            SystemKind::RadRissGnss => "rad-riss-gnss",
            SystemKind::MagRadRissGnss => "mag-rad-riss-gnss",
            SystemKind::FosRadRissGnss => "fos-rad-riss-gnss",
        }
    }

    /// Why this system cannot run yet, if it cannot. The radar systems run the radar aiding of
    /// [`crate::nav::radar`] (its method, `--radar-method`, is checked when the navigator config
    /// is validated).
    pub fn unavailable(self) -> Option<&'static str> {
        match self {
            SystemKind::RissGnss
            | SystemKind::MagRissGnss
            | SystemKind::RadRissGnss
            | SystemKind::MagRadRissGnss => None,
            // Runs as EKF1 Mag/RISS/GNSS + EKF2 Mag/RISS + FOS (`nav::fusion::Pipeline`); the
            // radar aiding of EKF2 is not wired into the pipeline.
            SystemKind::FosRadRissGnss => None,
        }
    }

    /// The single-EKF system that uses every aiding sensor a car has (`--system auto`, the
    /// default): magnetic-azimuth updates where it has a magnetometer or compass, radar aiding
    /// where it has an ACC radar. On the real RAV4 drive (radar, no magnetometer) the radar
    /// system keeps 30 s outages at 0.65-0.97 m RMSE where RISS/GNSS alone reaches 1.57 m.
    pub fn for_sensors(magnetic: bool, radar: bool) -> SystemKind {
        match (magnetic, radar) {
            (false, false) => SystemKind::RissGnss,
            (true, false) => SystemKind::MagRissGnss,
            (false, true) => SystemKind::RadRissGnss,
            (true, true) => SystemKind::MagRadRissGnss,
        }
    }

    /// A system name; `fos` is short for `fos-rad-riss-gnss`.
    pub fn parse(s: &str) -> Option<Self> {
        if s == "fos" {
            return Some(SystemKind::FosRadRissGnss);
        }
        [
            SystemKind::RissGnss,
            SystemKind::MagRissGnss,
            SystemKind::RadRissGnss,
            SystemKind::MagRadRissGnss,
            SystemKind::FosRadRissGnss,
        ]
        .into_iter()
        .find(|k| k.as_str() == s)
    }
}

/// One output epoch.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Solution {
    pub t: f64,
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub height_m: f64,
    pub vel_e_mps: f64,
    pub vel_n_mps: f64,
    pub vel_u_mps: f64,
    /// Degrees clockwise from true north, [0, 360).
    pub azimuth_deg: f64,
    pub pitch_deg: f64,
    pub roll_deg: f64,
    /// Horizontal 1-sigma position uncertainty from the covariance, metres.
    pub h_std_m: f64,
    /// 1-sigma north, east and up position uncertainty from the covariance, metres
    /// (what gpsd's `epy`/`epx`/`epv` and NMEA GST report).
    pub std_n_m: f64,
    pub std_e_m: f64,
    pub std_u_m: f64,
    pub mode: NavMode,
    pub system: SystemKind,
    /// GNSS consistency and dead-reckoning integrity flags (see [`super::integrity`]).
    pub integrity: super::integrity::IntegrityFlags,
}
