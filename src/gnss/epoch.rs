//! The epoch assembler: merges every sentence of one receiver cycle (one UTC time of day) into a
//! single [`GnssFix`], and carries the calendar date across sentences that have none.
//!
//! An epoch is keyed by its time of day in integer microseconds. Sentences that carry a time
//! (GGA, RMC, GST, ZDA, GLL) open a new epoch when their time differs from the open one, which
//! closes the open epoch. Sentences without a time (VTG, GSA, HDT) join the open epoch, because
//! receivers send them after the timed sentence of their cycle (u-blox: RMC VTG GGA GSA.. GST
//! ZDA; Quectel: GGA GLL GSA.. RMC VTG ZDA; OxTS: GGA HDT ZDA RMC). If no epoch is open (start
//! of input, or after [`EpochAssembler::flush`]) they wait in a time-less epoch that the next
//! timed sentence adopts.
//!
//! Date: ZDA (4-digit year) wins, then RMC `ddmmyy` with the century last seen in ZDA (2000
//! until then — gpsd's `CENTURY_BASE` rule), then the date carried from the last dated epoch
//! (or the caller's `--date`) with midnight rollover: a time of day more than 12 h earlier than
//! the previous epoch's is the next day (GGA-only stretches across 00:00), more than 12 h later
//! is the previous day (a late sentence from before midnight).
//!
//! Fix mode, as gpsd derives it: any explicit invalidity in the cycle (GGA quality 0, RMC or GLL
//! status `V` / mode `N`, GSA mode 1) means no fix; otherwise the GSA mode when a GSA was sent
//! (the highest over per-constellation GSAs), else 3D when GGA gave an altitude, else 2D.
//! One deliberate difference: for a cycle with only RMC/GLL after 3D cycles, gpsd keeps the
//! previous 3D mode (its fix state is sticky across sentences); canav judges each cycle on its
//! own sentences and says 2D, because that cycle carries no altitude. None of the gpsd
//! regression logs contains such a cycle after a 3D one.

use chrono::{Days, NaiveDate};

use super::field::US_PER_DAY;
use super::fix::{FixMode, GnssFix};
use super::sentence::{Gga, Gll, Gst, Rmc, Sentence, Vtg};

/// Knots to metres per second (1 kn = 1852 m / 3600 s).
const MPS_PER_KNOT: f64 = 1852.0 / 3600.0;
const HALF_DAY_US: u64 = US_PER_DAY / 2;

/// Everything collected for one time of day.
#[derive(Debug, Default, Clone)]
struct Epoch {
    tod_us: Option<u64>,
    date: Option<NaiveDate>,
    date_from_zda: bool,
    gga: Option<Gga>,
    rmc: Option<Rmc>,
    gll: Option<Gll>,
    vtg: Option<Vtg>,
    gst: Option<Gst>,
    gsa_mode: Option<u8>,
    gsa_hdop: Option<f64>,
    heading_deg: Option<f64>,
}

/// What a closed epoch turned into.
#[derive(Debug, Clone, PartialEq)]
pub enum Closed {
    Fix(GnssFix),
    /// The cycle had no usable position (fix loss, or only VTG/GSA/HDT/GST).
    NoFix {
        tod_us: u64,
    },
    /// A valid position but no date is known yet (GGA-only log without `--date`).
    Undated {
        tod_us: u64,
    },
}

/// Result of pushing one sentence.
#[derive(Debug, Clone, PartialEq)]
pub enum Pushed {
    /// Merged into the open epoch; possibly closing the previous one.
    Merged(Option<Closed>),
    /// Tagged with the time of the epoch that was just closed (arrived after `flush`, or out of
    /// order): dropped, so each time of day yields at most one fix in a row.
    Late,
}

/// See the module documentation.
#[derive(Debug, Clone)]
pub struct EpochAssembler {
    open: Option<Epoch>,
    last_closed_tod: Option<u64>,
    /// Date of the last dated epoch and its time of day (None: from the caller, no epoch yet).
    anchor: Option<(NaiveDate, Option<u64>)>,
    century: u32,
}

impl EpochAssembler {
    pub fn new(date: Option<NaiveDate>) -> Self {
        EpochAssembler {
            open: None,
            last_closed_tod: None,
            anchor: date.map(|d| (d, None)),
            century: 2000,
        }
    }

    /// Calendar date of an RMC `ddmmyy` under the current century; None if not a real date.
    pub fn rmc_date(&self, (d, m, yy): (u32, u32, u32)) -> Option<NaiveDate> {
        NaiveDate::from_ymd_opt((self.century + yy) as i32, m, d)
    }

    /// Add a decoded sentence. `date` is the sentence's own calendar date already validated by
    /// the caller (RMC via [`Self::rmc_date`], or ZDA).
    pub fn push(&mut self, s: Sentence, date: Option<NaiveDate>) -> Pushed {
        let mut closed = None;
        if let Some(tod) = s.time_of_day_us() {
            let open_tod = self.open.as_ref().and_then(|e| e.tod_us);
            if open_tod != Some(tod) {
                if self.last_closed_tod == Some(tod) {
                    return Pushed::Late;
                }
                if open_tod.is_some() {
                    closed = self.close();
                }
            }
            self.open.get_or_insert_with(Epoch::default).tod_us = Some(tod);
        }
        let e = self.open.get_or_insert_with(Epoch::default);
        match s {
            Sentence::Gga(g) => e.gga = Some(g),
            Sentence::Rmc(r) => {
                if !e.date_from_zda && date.is_some() {
                    e.date = date;
                }
                e.rmc = Some(r);
            }
            Sentence::Gll(g) => e.gll = Some(g),
            Sentence::Vtg(v) => e.vtg = Some(v),
            Sentence::Gst(g) => e.gst = Some(g),
            Sentence::Gsa(g) => {
                if let Some(m) = g.mode {
                    e.gsa_mode = Some(e.gsa_mode.map_or(m, |old| old.max(m)));
                }
                e.gsa_hdop = g.hdop.or(e.gsa_hdop);
            }
            Sentence::Hdt(h) => e.heading_deg = h.heading_deg.or(e.heading_deg),
            Sentence::Zda(z) => {
                if let Some(d) = date {
                    e.date = Some(d);
                    e.date_from_zda = true;
                    if let Some(y) = z.year {
                        self.century = y - y % 100;
                    }
                }
            }
        }
        Pushed::Merged(closed)
    }

    /// Close the open epoch now (end of input, or a live source after a quiet gap so the fix is
    /// not held back until the next cycle starts). A time-less epoch (only VTG/GSA/HDT so far)
    /// stays open for the next timed sentence.
    pub fn flush(&mut self) -> Option<Closed> {
        if self.open.as_ref().is_some_and(|e| e.tod_us.is_some()) {
            self.close()
        } else {
            None
        }
    }

    fn close(&mut self) -> Option<Closed> {
        let e = self.open.take()?;
        let tod_us = e.tod_us?;
        self.last_closed_tod = Some(tod_us);
        let date = self.resolve_date(tod_us, e.date);
        Some(match build_fix(&e, tod_us, date) {
            Some(Some(fix)) => Closed::Fix(fix),
            Some(None) => Closed::Undated { tod_us },
            None => Closed::NoFix { tod_us },
        })
    }

    fn resolve_date(&mut self, tod_us: u64, own: Option<NaiveDate>) -> Option<NaiveDate> {
        let date = match (own, self.anchor) {
            (Some(d), _) => d,
            (None, Some((d, Some(prev)))) if tod_us + HALF_DAY_US < prev => {
                d.checked_add_days(Days::new(1))?
            }
            (None, Some((d, Some(prev)))) if tod_us > prev + HALF_DAY_US => {
                d.checked_sub_days(Days::new(1))?
            }
            (None, Some((d, _))) => d,
            (None, None) => return None,
        };
        self.anchor = Some((date, Some(tod_us)));
        Some(date)
    }
}

/// None: no usable fix; Some(None): a fix without date; Some(Some(fix)).
fn build_fix(e: &Epoch, tod_us: u64, date: Option<NaiveDate>) -> Option<Option<GnssFix>> {
    let gga = e.gga.as_ref();
    let rmc = e.rmc.as_ref();
    let gll = e.gll.as_ref();
    let invalid = gga.is_some_and(|g| g.quality == Some(0))
        || rmc.is_some_and(|r| !r.valid)
        || gll.is_some_and(|g| !g.valid)
        || e.gsa_mode == Some(1);
    if invalid {
        return None;
    }
    let (lat_deg, lon_deg) = [
        gga.and_then(|g| g.lat_deg.zip(g.lon_deg)),
        rmc.and_then(|r| r.lat_deg.zip(r.lon_deg)),
        gll.and_then(|g| g.lat_deg.zip(g.lon_deg)),
    ]
    .into_iter()
    .flatten()
    .next()?;
    // A GGA with an empty quality field says nothing about validity; it still has to be
    // confirmed by another sentence of the cycle.
    if gga.is_some_and(|g| g.quality.is_none()) && rmc.is_none() && gll.is_none() {
        return None;
    }
    let alt_msl_m = gga.and_then(|g| g.alt_msl_m);
    let mode = match e.gsa_mode {
        Some(3) => FixMode::Fix3d,
        Some(_) => FixMode::Fix2d,
        None if alt_msl_m.is_some() => FixMode::Fix3d,
        None => FixMode::Fix2d,
    };
    let date = match date {
        Some(d) => d,
        None => return Some(None),
    };
    let days = date
        .signed_duration_since(NaiveDate::from_ymd_opt(1970, 1, 1)?)
        .num_days();
    let t_unix = days as f64 * 86_400.0 + tod_us as f64 / 1e6;
    let geoid_sep_m = gga.and_then(|g| g.geoid_sep_m);
    let vtg = e.vtg.as_ref().filter(|v| !v.not_valid);
    let speed_mps = rmc
        .and_then(|r| r.speed_knots)
        .or_else(|| vtg.and_then(|v| v.speed_knots))
        .map(|kn| kn * MPS_PER_KNOT)
        .or_else(|| vtg.and_then(|v| v.speed_kmh).map(|k| k / 3.6));
    let course_deg = rmc
        .and_then(|r| r.course_deg)
        .or_else(|| vtg.and_then(|v| v.course_true_deg));
    let quality = gga
        .and_then(|g| g.quality)
        .or_else(|| rmc.and_then(|r| r.faa_mode).map(faa_quality))
        .unwrap_or(1);
    let gst = e.gst.as_ref();
    Some(Some(GnssFix {
        t_unix,
        lat_deg,
        lon_deg,
        alt_msl_m,
        alt_hae_m: alt_msl_m.zip(geoid_sep_m).map(|(a, n)| a + n),
        geoid_sep_m,
        mode,
        quality,
        sats: gga.and_then(|g| g.sats),
        hdop: gga.and_then(|g| g.hdop).or(e.gsa_hdop),
        speed_mps,
        course_deg,
        heading_deg: e.heading_deg,
        sigma_lat_m: gst.and_then(|g| g.sigma_lat_m),
        sigma_lon_m: gst.and_then(|g| g.sigma_lon_m),
        sigma_alt_m: gst.and_then(|g| g.sigma_alt_m),
    }))
}

/// FAA mode indicator (RMC without GGA) -> GGA-style quality.
fn faa_quality(c: char) -> u8 {
    match c {
        'D' => 2,
        'P' => 3,
        'R' => 4,
        'F' => 5,
        'E' => 6,
        'M' => 7,
        'S' => 8,
        'N' => 0,
        _ => 1,
    }
}
