//! The Prometheus metrics of the live gateway: one registry, every family canav exports.
//!
//! Owns metric names, help texts, labels and buckets (so the Grafana dashboard in
//! `deploy/grafana/` and this file are the two places a name appears). Names follow Prometheus
//! conventions: `canav_` prefix, base units in the name (`_seconds`, `_meters`), counters end in
//! `_total` (prometheus-client appends it). Cheap to update from any task: every handle is an
//! atomic behind an `Arc`.

use prometheus_client::encoding::{EncodeLabelSet, EncodeLabelValue};
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{exponential_buckets, Histogram};
use prometheus_client::registry::Registry;
use std::sync::atomic::AtomicU64;

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct BusLabel {
    pub bus: String,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct BusReasonLabel {
    pub bus: String,
    pub reason: String,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct BusClassLabel {
    pub bus: String,
    pub class: String,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct SourceLabel {
    pub source: String,
}

/// `result` label of `canav_nav_updates_total`.
#[derive(Clone, Debug, Hash, PartialEq, Eq)]
pub enum UpdateResult {
    Accepted,
    Rejected,
}

impl EncodeLabelValue for UpdateResult {
    fn encode(
        &self,
        e: &mut prometheus_client::encoding::LabelValueEncoder,
    ) -> Result<(), std::fmt::Error> {
        use std::fmt::Write;
        e.write_str(match self {
            UpdateResult::Accepted => "accepted",
            UpdateResult::Rejected => "rejected",
        })
    }
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct UpdateLabel {
    pub source: String,
    pub result: UpdateResult,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct ChannelLabel {
    pub channel: String,
    pub source: String,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct ModeLabel {
    pub mode: String,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct FlagLabel {
    pub flag: String,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct ResultLabel {
    pub result: String,
}

type GaugeF = Gauge<f64, AtomicU64>;

/// Every metric canav exports. Clone freely: clones share the same values.
#[derive(Clone)]
pub struct Metrics {
    pub can_frames_received: Family<BusLabel, Counter>,
    pub can_frames_decoded: Family<BusLabel, Counter>,
    pub can_frames_undecodable: Family<BusLabel, Counter>,
    pub can_decode_errors: Family<BusReasonLabel, Counter>,
    pub can_error_frames: Family<BusClassLabel, Counter>,
    pub can_bus_off: Family<BusLabel, Counter>,
    pub can_bus_up: Family<BusLabel, Gauge>,
    pub can_reopens: Family<BusLabel, Counter>,
    pub can_rx_timestamp_fallback: Family<BusLabel, Counter>,
    pub can_rx_filter_ids: Family<BusLabel, Gauge>,
    pub can_rx_buffer_bytes: Family<BusLabel, Gauge>,
    pub can_tx_frames: Family<BusLabel, Counter>,
    pub can_tx_errors: Family<BusReasonLabel, Counter>,
    pub gnss_lines: Counter,
    pub gnss_fixes: Family<SourceLabel, Counter>,
    pub gnss_fix_age_seconds: GaugeF,
    pub gnss_serial_up: Gauge,
    pub gnss_reopens: Counter,
    pub nav_updates: Family<UpdateLabel, Counter>,
    pub nav_solutions: Counter,
    pub nav_mode: Family<ModeLabel, Gauge>,
    pub nav_horizontal_std_meters: GaugeF,
    /// GNSS time offset τ the navigator applies (bus time − fix time tag).
    pub nav_gnss_clock_offset_seconds: GaugeF,
    pub nav_gnss_outage_seconds: GaugeF,
    pub nav_events_reordered: Counter,
    pub health_flag: Family<FlagLabel, Gauge>,
    pub loop_latency_seconds: Histogram,
    /// The stages of the loop latency: kernel rx timestamp -> the navigator task takes the
    /// frame from its queue (receive task scheduling, channel), and the navigator task's own
    /// time on one input (decode, navigator, encode).
    pub input_wait_seconds: Histogram,
    pub nav_step_seconds: Histogram,
    /// Frames a CAN receive task took from its socket per wake-up (one queue send each).
    pub can_rx_batch_frames: Histogram,
    pub channel_dropped: Family<ChannelLabel, Counter>,
    pub state_saves: Family<ResultLabel, Counter>,
    pub state_restored: Gauge,
}

/// Latency buckets: 20 µs .. ~1.6 s in ratio 1.25 steps, fine enough for p50/p99 to about ±12%.
fn latency_buckets() -> impl Iterator<Item = f64> {
    exponential_buckets(20e-6, 1.25, 51)
}

impl Metrics {
    /// Creates the metrics and registers them into a new registry.
    pub fn new() -> (Self, Registry) {
        let m = Metrics {
            can_frames_received: Family::default(),
            can_frames_decoded: Family::default(),
            can_frames_undecodable: Family::default(),
            can_decode_errors: Family::default(),
            can_error_frames: Family::default(),
            can_bus_off: Family::default(),
            can_bus_up: Family::default(),
            can_reopens: Family::default(),
            can_rx_timestamp_fallback: Family::default(),
            can_rx_filter_ids: Family::default(),
            can_rx_buffer_bytes: Family::default(),
            can_tx_frames: Family::default(),
            can_tx_errors: Family::default(),
            gnss_lines: Counter::default(),
            gnss_fixes: Family::default(),
            gnss_fix_age_seconds: GaugeF::default(),
            gnss_serial_up: Gauge::default(),
            gnss_reopens: Counter::default(),
            nav_updates: Family::default(),
            nav_solutions: Counter::default(),
            nav_mode: Family::default(),
            nav_horizontal_std_meters: GaugeF::default(),
            nav_gnss_clock_offset_seconds: GaugeF::default(),
            nav_gnss_outage_seconds: GaugeF::default(),
            nav_events_reordered: Counter::default(),
            health_flag: Family::default(),
            loop_latency_seconds: Histogram::new(latency_buckets()),
            input_wait_seconds: Histogram::new(latency_buckets()),
            nav_step_seconds: Histogram::new(latency_buckets()),
            // 1, 2, 4, .., 128: the batch is at most can_io::RX_BATCH_MAX (64) frames.
            can_rx_batch_frames: Histogram::new(exponential_buckets(1.0, 2.0, 8)),
            channel_dropped: Family::default(),
            state_saves: Family::default(),
            state_restored: Gauge::default(),
        };
        let mut r = Registry::with_prefix("canav");
        r.register(
            "can_frames_received",
            "CAN frames received per bus (data and remote)",
            m.can_frames_received.clone(),
        );
        r.register(
            "can_frames_decoded",
            "CAN frames that produced measurements",
            m.can_frames_decoded.clone(),
        );
        r.register(
            "can_frames_undecodable",
            "CAN frames that produced no measurement (unknown id or decode error)",
            m.can_frames_undecodable.clone(),
        );
        r.register(
            "can_decode_errors",
            "CAN decode errors by reason",
            m.can_decode_errors.clone(),
        );
        r.register(
            "can_error_frames",
            "CAN error frames by error class",
            m.can_error_frames.clone(),
        );
        r.register(
            "can_bus_off",
            "Bus-off events reported by the controller",
            m.can_bus_off.clone(),
        );
        r.register(
            "can_bus_up",
            "1 when the CAN interface is open and up",
            m.can_bus_up.clone(),
        );
        r.register(
            "can_reopens",
            "CAN interface (re)open attempts after a failure",
            m.can_reopens.clone(),
        );
        r.register(
            "can_rx_timestamp_fallback",
            "Frames without a kernel receive timestamp (stamped with receive time instead)",
            m.can_rx_timestamp_fallback.clone(),
        );
        r.register(
            "can_rx_filter_ids",
            "Ids in the receive socket's kernel filter (0: every frame is delivered)",
            m.can_rx_filter_ids.clone(),
        );
        r.register(
            "can_rx_buffer_bytes",
            "Receive socket queue limit in bytes, as the kernel reports it (SO_RCVBUF)",
            m.can_rx_buffer_bytes.clone(),
        );
        r.register(
            "can_tx_frames",
            "CAN frames transmitted",
            m.can_tx_frames.clone(),
        );
        r.register(
            "can_tx_errors",
            "CAN transmit errors by reason",
            m.can_tx_errors.clone(),
        );
        r.register(
            "gnss_lines",
            "NMEA lines read from the serial device",
            m.gnss_lines.clone(),
        );
        r.register(
            "gnss_fixes",
            "GNSS epochs completed, by source",
            m.gnss_fixes.clone(),
        );
        r.register_with_unit(
            "gnss_fix_age",
            "Time since the last valid GNSS fix",
            prometheus_client::registry::Unit::Seconds,
            m.gnss_fix_age_seconds.clone(),
        );
        r.register(
            "gnss_serial_up",
            "1 when the GNSS serial device is open",
            m.gnss_serial_up.clone(),
        );
        r.register(
            "gnss_reopens",
            "GNSS serial device (re)open attempts after a failure",
            m.gnss_reopens.clone(),
        );
        r.register(
            "nav_updates",
            "Navigator measurement updates by source and result",
            m.nav_updates.clone(),
        );
        r.register(
            "nav_solutions",
            "Navigation solutions produced",
            m.nav_solutions.clone(),
        );
        r.register(
            "nav_mode",
            "Current navigation mode (1 for the active one)",
            m.nav_mode.clone(),
        );
        r.register_with_unit(
            "nav_horizontal_std",
            "Horizontal 1-sigma position uncertainty",
            prometheus_client::registry::Unit::Other("meters".into()),
            m.nav_horizontal_std_meters.clone(),
        );
        r.register_with_unit(
            "nav_gnss_clock_offset",
            "GNSS time offset applied to fixes: bus (CAN) time minus the fix's GNSS time tag",
            prometheus_client::registry::Unit::Seconds,
            m.nav_gnss_clock_offset_seconds.clone(),
        );
        r.register_with_unit(
            "nav_gnss_outage",
            "Duration of the current GNSS outage (0 while GNSS is fresh)",
            prometheus_client::registry::Unit::Seconds,
            m.nav_gnss_outage_seconds.clone(),
        );
        r.register(
            "nav_events_reordered",
            "Events older than the last one pushed (clamped to keep navigator time monotonic)",
            m.nav_events_reordered.clone(),
        );
        r.register(
            "health_flag",
            "Status health flags as transmitted in CANAV_Status",
            m.health_flag.clone(),
        );
        r.register_with_unit(
            "loop_latency",
            "CAN frame kernel receive timestamp to solution frames written on the output bus",
            prometheus_client::registry::Unit::Seconds,
            m.loop_latency_seconds.clone(),
        );
        r.register_with_unit(
            "input_wait",
            "CAN frame kernel receive timestamp to the navigator task taking it from its queue",
            prometheus_client::registry::Unit::Seconds,
            m.input_wait_seconds.clone(),
        );
        r.register_with_unit(
            "nav_step",
            "Time the navigator task spends per input frame or GNSS epoch (decode, navigation, output encoding; a batch's time is spread evenly over its frames)",
            prometheus_client::registry::Unit::Seconds,
            m.nav_step_seconds.clone(),
        );
        r.register(
            "can_rx_batch_frames",
            "CAN frames a receive task took from its socket per wake-up (one queue send each)",
            m.can_rx_batch_frames.clone(),
        );
        r.register(
            "channel_dropped",
            "Items dropped because a bounded channel was full",
            m.channel_dropped.clone(),
        );
        r.register(
            "state_saves",
            "Calibration state saves by result",
            m.state_saves.clone(),
        );
        r.register(
            "state_restored",
            "1 when calibration state was restored from disk at start",
            m.state_restored.clone(),
        );
        (m, r)
    }

    pub fn bus(bus: &str) -> BusLabel {
        BusLabel {
            bus: bus.to_owned(),
        }
    }

    /// Sets the mode state-set: 1 for `mode`, 0 for every other mode.
    pub fn set_mode(&self, mode: crate::nav::NavMode) {
        use crate::nav::NavMode::*;
        for m in [Init, Gnss, DeadReckoning, Radar, Fos] {
            self.nav_mode
                .get_or_create(&ModeLabel {
                    mode: m.as_str().into(),
                })
                .set(i64::from(m == mode));
        }
    }

    pub fn drop_counter(&self, channel: &str, source: &str) -> Counter {
        self.channel_dropped
            .get_or_create(&ChannelLabel {
                channel: channel.into(),
                source: source.into(),
            })
            .clone()
    }
}

/// Text exposition (OpenMetrics) of a registry.
pub fn encode(registry: &Registry) -> String {
    let mut out = String::new();
    // Writing into a String cannot fail.
    let _ = prometheus_client::encoding::text::encode(&mut out, registry);
    out
}

/// Approximate quantile from a Prometheus histogram exposition (linear interpolation inside the
/// bucket, as PromQL's histogram_quantile does). Used by the latency benchmark and tests.
pub fn histogram_quantile(exposition: &str, name: &str, q: f64) -> Option<f64> {
    let prefix = format!("{name}_bucket{{");
    let mut buckets: Vec<(f64, f64)> = Vec::new();
    for line in exposition.lines() {
        let Some(rest) = line.strip_prefix(&prefix) else {
            continue;
        };
        let le_start = rest.find("le=\"")? + 4;
        let le_end = le_start + rest[le_start..].find('"')?;
        let le = match &rest[le_start..le_end] {
            "+Inf" => f64::INFINITY,
            s => s.parse().ok()?,
        };
        let count: f64 = rest.rsplit(' ').next()?.parse().ok()?;
        buckets.push((le, count));
    }
    buckets.sort_by(|a, b| a.0.total_cmp(&b.0));
    let total = buckets.last()?.1;
    if total <= 0.0 {
        return None;
    }
    let rank = q * total;
    let mut prev = (0.0, 0.0);
    for &(le, count) in &buckets {
        if count >= rank {
            if le.is_infinite() {
                return Some(prev.0);
            }
            let in_bucket = count - prev.1;
            let frac = if in_bucket > 0.0 {
                (rank - prev.1) / in_bucket
            } else {
                0.0
            };
            return Some(prev.0 + (le - prev.0) * frac);
        }
        prev = (le, count);
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_follow_conventions_and_quantiles_interpolate() {
        let (m, r) = Metrics::new();
        m.can_frames_received
            .get_or_create(&Metrics::bus("can0"))
            .inc_by(3);
        m.set_mode(crate::nav::NavMode::Gnss);
        // 100 observations uniform in the bucket (20e-6*1.25^k): p50 must land inside the
        // bucket that holds the 50th, computed independently here.
        for i in 0..100 {
            m.loop_latency_seconds.observe(1e-3 + f64::from(i) * 1e-5);
        }
        let text = encode(&r);
        assert!(
            text.contains("canav_can_frames_received_total{bus=\"can0\"} 3"),
            "{text}"
        );
        assert!(text.contains("canav_nav_mode{mode=\"gnss\"} 1"));
        assert!(text.contains("canav_nav_mode{mode=\"init\"} 0"));
        assert!(text.contains("# TYPE canav_loop_latency_seconds histogram"));
        assert!(text.contains("# TYPE canav_nav_horizontal_std_meters gauge"));
        assert!(text.contains("# TYPE canav_nav_gnss_clock_offset_seconds gauge"));
        let p50 = histogram_quantile(&text, "canav_loop_latency_seconds", 0.5).unwrap();
        // True median 1.495e-3; bucket interpolation is within one bucket ratio (1.25).
        assert!(
            (1.495e-3 / 1.25..1.495e-3 * 1.25).contains(&p50),
            "p50 {p50}"
        );
        let p100 = histogram_quantile(&text, "canav_loop_latency_seconds", 1.0).unwrap();
        assert!((1.99e-3..=1.99e-3 * 1.25).contains(&p100), "p100 {p100}");
    }
}
