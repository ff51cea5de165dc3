//! Magnetic declination and reference field from the World Magnetic Model (spec §4.3 \[D\]), and the
//! pure unix-time → decimal-year conversion it needs.
//!
//! The thesis took D from the NOAA calculator (thesis.txt L1786-1790); we evaluate the WMM (the
//! `world_magnetic_model` crate bundles WMM2020 and WMM2025, valid 2020-01-01 .. 2029-12-31) at the
//! current position and date. D is east positive, so true azimuth = magnetic heading + D.
//!
//! Dates outside the bundled epochs (e.g. the thesis's 2016-2017 drives) are an error of
//! [`wmm_field`]; [`DeclinationCache`] can instead clamp the date to the nearest valid day and
//! inflate σ_D by [`CLAMP_SIGMA_DEG_PER_YEAR`] per year of extrapolation (at most
//! [`CLAMP_SIGMA_MAX_YEARS`] worth) (secular change of D is
//! typically below 0.2°/yr at mid latitudes), which is better than no azimuth at all.

use std::f64::consts::PI;

use chrono::{DateTime, Datelike, NaiveDate};
use world_magnetic_model::time::Date;
use world_magnetic_model::uom::si::angle::{degree, radian};
use world_magnetic_model::uom::si::f32::{Angle, Length};
use world_magnetic_model::uom::si::length::meter;
use world_magnetic_model::uom::si::magnetic_flux_density::nanotesla;
use world_magnetic_model::GeomagneticField;

use super::MagError;

/// σ_D added per year of date clamping.
pub const CLAMP_SIGMA_DEG_PER_YEAR: f64 = 0.2;
/// The σ_D inflation stops growing after this many years: a date decades off is a clock or log
/// timestamp problem (relative CAN timestamps read as 1970), and the current-epoch declination is
/// still the best available guess. The clamping is counted in the processor's stats.
pub const CLAMP_SIGMA_MAX_YEARS: f64 = 10.0;

/// The WMM field at one place and date.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WmmField {
    /// Declination D, radians, east positive.
    pub declination_rad: f64,
    /// WMM 1-sigma uncertainty of D (location dependent), radians.
    pub sigma_declination_rad: f64,
    /// Horizontal intensity H, nT.
    pub h_nt: f64,
    /// Vertical component Z, nT, positive **down** (WMM convention).
    pub z_nt: f64,
}

fn days_in_year(year: i32) -> u32 {
    if NaiveDate::from_ymd_opt(year, 2, 29).is_some() {
        366
    } else {
        365
    }
}

/// Decimal year of a unix time (UTC, leap seconds ignored as unix time does): the year plus the
/// elapsed fraction of that calendar year. Pure: no clock is read.
pub fn decimal_year_from_unix(t_unix: f64) -> f64 {
    if !t_unix.is_finite() {
        return f64::NAN;
    }
    let secs = t_unix.floor();
    let frac = t_unix - secs;
    let Some(dt) = DateTime::from_timestamp(secs as i64, 0) else {
        return f64::NAN;
    };
    let year = dt.year();
    let Some(start) = NaiveDate::from_ymd_opt(year, 1, 1)
        .and_then(|d| d.and_hms_opt(0, 0, 0))
        .map(|d| d.and_utc().timestamp())
    else {
        return f64::NAN;
    };
    let elapsed = (secs as i64 - start) as f64 + frac;
    year as f64 + elapsed / (days_in_year(year) as f64 * 86_400.0)
}

/// The calendar day a decimal year falls on (the WMM crate works at day resolution).
fn date_of(decimal_year: f64) -> Result<Date, MagError> {
    if !decimal_year.is_finite() || !(-9999.0..=9999.0).contains(&decimal_year) {
        return Err(MagError::InvalidInput("decimal year"));
    }
    let year = decimal_year.floor() as i32;
    let ndays = days_in_year(year);
    let ordinal = (((decimal_year - year as f64) * ndays as f64).floor() as u32 + 1).min(ndays);
    Date::from_ordinal_date(year, ordinal as u16).map_err(|_| MagError::InvalidInput("date"))
}

fn decimal_year_of(date: Date) -> f64 {
    let year = date.year();
    year as f64 + (date.ordinal() as f64 - 1.0) / days_in_year(year) as f64
}

/// Wrap a longitude to [−π, π] as the WMM crate requires.
fn wrap_lon(lon_rad: f64) -> f64 {
    let w = (lon_rad + PI).rem_euclid(2.0 * PI) - PI;
    if w < -PI {
        -PI
    } else {
        w
    }
}

/// Evaluate the WMM. Height is above the WGS84 ellipsoid.
pub fn wmm_field(
    lat_rad: f64,
    lon_rad: f64,
    height_m: f64,
    decimal_year: f64,
) -> Result<WmmField, MagError> {
    if !(lat_rad.is_finite() && lon_rad.is_finite() && height_m.is_finite()) {
        return Err(MagError::InvalidInput("position"));
    }
    let date = date_of(decimal_year)?;
    let field = GeomagneticField::new(
        Length::new::<meter>(height_m as f32),
        Angle::new::<radian>(lat_rad as f32),
        Angle::new::<radian>(wrap_lon(lon_rad) as f32),
        date,
    )?;
    Ok(WmmField {
        declination_rad: field.declination().get::<radian>() as f64,
        sigma_declination_rad: field.declination_uncertainty().get::<degree>() as f64 * PI / 180.0,
        h_nt: field.h().get::<nanotesla>() as f64,
        z_nt: field.z().get::<nanotesla>() as f64,
    })
}

/// Magnetic declination D (radians, east positive) from the World Magnetic Model.
pub fn declination_rad(
    lat_rad: f64,
    lon_rad: f64,
    height_m: f64,
    decimal_year: f64,
) -> Result<f64, MagError> {
    wmm_field(lat_rad, lon_rad, height_m, decimal_year).map(|f| f.declination_rad)
}

/// A field evaluation plus how it was obtained.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CachedField {
    pub field: WmmField,
    /// Years the date was moved to fit the model (0 when inside).
    pub clamped_years: f64,
}

/// Re-evaluates the WMM only when the vehicle has moved ≳ 1 km or a day has passed: declination
/// gradients are well below 0.1°/km away from the poles, and its secular change far below 0.01°/day.
#[derive(Debug, Clone, Default)]
pub struct DeclinationCache {
    key: Option<(f64, f64, f64, f64)>,
    last: Option<Result<CachedField, MagError>>,
    clamp_dates: bool,
}

const MOVE_RAD: f64 = 1.5e-4; // ≈ 1 km of latitude
const MOVE_YEARS: f64 = 1.0 / 365.0;
const MOVE_HEIGHT_M: f64 = 500.0;

impl DeclinationCache {
    pub fn new(clamp_dates: bool) -> Self {
        DeclinationCache {
            key: None,
            last: None,
            clamp_dates,
        }
    }

    pub fn get(
        &mut self,
        lat_rad: f64,
        lon_rad: f64,
        height_m: f64,
        decimal_year: f64,
    ) -> Result<CachedField, MagError> {
        if let (Some((la, lo, h, y)), Some(last)) = (self.key, &self.last) {
            if (lat_rad - la).abs() < MOVE_RAD
                && (wrap_lon(lon_rad - lo)).abs() * la.cos().max(0.01) < MOVE_RAD
                && (height_m - h).abs() < MOVE_HEIGHT_M
                && (decimal_year - y).abs() < MOVE_YEARS
            {
                return last.clone();
            }
        }
        let r = self.evaluate(lat_rad, lon_rad, height_m, decimal_year);
        self.key = Some((lat_rad, lon_rad, height_m, decimal_year));
        self.last = Some(r.clone());
        r
    }

    fn evaluate(
        &self,
        lat_rad: f64,
        lon_rad: f64,
        height_m: f64,
        decimal_year: f64,
    ) -> Result<CachedField, MagError> {
        match wmm_field(lat_rad, lon_rad, height_m, decimal_year) {
            Ok(field) => Ok(CachedField {
                field,
                clamped_years: 0.0,
            }),
            Err(MagError::Wmm(world_magnetic_model::Error::DateOutsideOfValidityRange {
                min_date,
                max_date,
            })) if self.clamp_dates => {
                let lo = decimal_year_of(min_date);
                let hi = decimal_year_of(max_date);
                let y = decimal_year.clamp(lo, hi);
                let mut field = wmm_field(lat_rad, lon_rad, height_m, y)?;
                let years = (decimal_year - y).abs();
                let extra =
                    (CLAMP_SIGMA_DEG_PER_YEAR * years.min(CLAMP_SIGMA_MAX_YEARS)).to_radians();
                field.sigma_declination_rad = field.sigma_declination_rad.hypot(extra);
                Ok(CachedField {
                    field,
                    clamped_years: years,
                })
            }
            Err(e) => Err(e),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn deg(lat: f64, lon: f64, h_km: f64, year: f64) -> f64 {
        declination_rad(lat.to_radians(), lon.to_radians(), h_km * 1000.0, year)
            .unwrap()
            .to_degrees()
    }

    #[test]
    fn matches_published_wmm2025_test_values() {
        // WMM2025 technical report (NOAA NCEI / BGS), test-value table: date, height (km),
        // latitude, longitude (0..360 east) → declination, degrees, printed to 0.01°.
        let table = [
            (2025.0, 0.0, 80.0, 0.0, 1.28),
            (2025.0, 0.0, 0.0, 120.0, -0.16),
            (2025.0, 0.0, -80.0, 240.0, 68.78),
            (2025.0, 100.0, 80.0, 0.0, 0.85),
            (2025.0, 100.0, 0.0, 120.0, -0.15),
            (2025.0, 100.0, -80.0, 240.0, 68.21),
            (2027.5, 0.0, 80.0, 0.0, 2.59),
            (2027.5, 0.0, 0.0, 120.0, -0.24),
            (2027.5, 0.0, -80.0, 240.0, 68.49),
            (2027.5, 100.0, 80.0, 0.0, 2.16),
            (2027.5, 100.0, 0.0, 120.0, -0.23),
            (2027.5, 100.0, -80.0, 240.0, 67.93),
        ];
        for (year, h_km, lat, lon, want) in table {
            let got = deg(lat, lon, h_km, year);
            // f32 synthesis inside the crate plus day resolution of the date: 0.02° slack.
            assert!(
                (got - want).abs() < 0.02,
                "{year} {lat} {lon}: {got} vs {want}"
            );
        }
    }

    #[test]
    fn sign_is_east_positive() {
        // Western Australia / eastern Australia have easterly declination (~ +12° at Sydney per
        // NOAA's calculator), Kingston ON / Reykjavik westerly.
        assert!(deg(-33.87, 151.21, 0.0, 2026.5) > 11.0);
        let kingston = deg(44.23, -76.49, 0.1, 2026.0);
        // The spec's sanity figure is ≈ −12.5° for 2016-2017; the WMM puts Kingston at about
        // −12° to −13° W in the 2020s as well (westward drift of a few tenths of a degree).
        assert!((-14.0..-10.5).contains(&kingston), "Kingston {kingston}");
        assert!(deg(64.15, -21.94, 0.0, 2026.5) < -10.0);
    }

    #[test]
    fn outside_model_epochs_is_an_error_or_clamped() {
        let lat = 44.23f64.to_radians();
        let lon = (-76.49f64).to_radians();
        assert!(matches!(
            declination_rad(lat, lon, 100.0, 2017.0),
            Err(MagError::Wmm(_))
        ));
        let mut strict = DeclinationCache::new(false);
        assert!(strict.get(lat, lon, 100.0, 2017.0).is_err());
        let mut cache = DeclinationCache::new(true);
        let c = cache.get(lat, lon, 100.0, 2017.0).unwrap();
        assert!((c.clamped_years - 3.0).abs() < 0.01);
        let d2020 = declination_rad(lat, lon, 100.0, 2020.0).unwrap();
        assert!((c.field.declination_rad - d2020).abs() < 1e-9);
        assert!(c.field.sigma_declination_rad > (0.5f64).to_radians());
    }

    #[test]
    fn bad_inputs_are_errors() {
        assert!(declination_rad(f64::NAN, 0.0, 0.0, 2026.0).is_err());
        assert!(declination_rad(2.0, 0.0, 0.0, 2026.0).is_err());
        assert!(declination_rad(0.5, 0.0, 0.0, f64::INFINITY).is_err());
        assert!(declination_rad(0.5, 0.0, 1e7, 2026.0).is_err());
        // Longitudes beyond ±180° are wrapped, not rejected.
        let a = declination_rad(0.5, 4.0, 0.0, 2026.0).unwrap();
        let b = declination_rad(0.5, 4.0 - 2.0 * PI, 0.0, 2026.0).unwrap();
        assert!((a - b).abs() < 1e-6);
    }

    #[test]
    fn decimal_year_is_exact_at_known_instants() {
        assert_eq!(decimal_year_from_unix(0.0), 1970.0);
        // 2026-01-01T00:00:00Z = 1767225600.
        assert!((decimal_year_from_unix(1_767_225_600.0) - 2026.0).abs() < 1e-12);
        // 2024 is a leap year: 2024-07-02T00:00:00Z (day 184, 183 days elapsed) = 1719878400.
        let y = decimal_year_from_unix(1_719_878_400.0);
        assert!((y - (2024.0 + 183.0 / 366.0)).abs() < 1e-12, "{y}");
        // Half a day into 2026.
        let y = decimal_year_from_unix(1_767_225_600.0 + 43_200.0);
        assert!((y - (2026.0 + 0.5 / 365.0)).abs() < 1e-12);
        assert!(decimal_year_from_unix(f64::NAN).is_nan());
        assert!(decimal_year_from_unix(1e30).is_nan());
        // date_of is the inverse at day resolution.
        let d = date_of(2024.0 + 183.5 / 366.0).unwrap();
        assert_eq!((d.year(), d.ordinal()), (2024, 184));
    }

    #[test]
    fn cache_reevaluates_after_moving() {
        let mut c = DeclinationCache::new(false);
        let a = c.get(0.7, -1.3, 0.0, 2026.0).unwrap().field.declination_rad;
        let same = c
            .get(0.7 + 1e-5, -1.3, 0.0, 2026.0)
            .unwrap()
            .field
            .declination_rad;
        assert_eq!(a, same);
        let moved = c.get(0.7, -1.0, 0.0, 2026.0).unwrap().field.declination_rad;
        let direct = declination_rad(0.7, -1.0, 0.0, 2026.0).unwrap();
        assert_eq!(moved, direct);
    }
}
