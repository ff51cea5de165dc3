//! The service's time base: the wall clock (live inputs) or a log clock (log replays).
//!
//! Live, events carry CLOCK_REALTIME stamps and "now" is the wall clock. When the inputs are
//! logs, events keep the log's own timestamps (so the navigator integrates real time steps and
//! the solution times are the drive's), and "now" is the log time that the replay has reached:
//! `t0 + speed × elapsed`. Everything in the service that compares an event time with "now"
//! (GNSS hold, staleness, status heartbeats) asks this clock, so a 2018 drive replayed today
//! looks fresh, and 4× replay ages inputs 4× faster.

use std::time::Duration;

use tokio::time::Instant;

#[derive(Debug, Clone, Copy)]
pub enum Clock {
    Wall,
    Log {
        /// Log time at `start`.
        t0: f64,
        start: Instant,
        speed: f64,
    },
}

impl Clock {
    /// A log clock starting now at log time `t0`.
    pub fn log(t0: f64, speed: f64) -> Self {
        Clock::Log {
            t0,
            start: Instant::now(),
            speed,
        }
    }

    pub fn is_wall(&self) -> bool {
        matches!(self, Clock::Wall)
    }

    /// The current time on the event time base.
    pub fn now(&self) -> f64 {
        match *self {
            Clock::Wall => super::now_unix(),
            Clock::Log { t0, start, speed } => t0 + start.elapsed().as_secs_f64() * speed,
        }
    }

    /// When an event at time `t` is due (log clock); now for the wall clock.
    pub fn due(&self, t: f64) -> Instant {
        match *self {
            Clock::Wall => Instant::now(),
            Clock::Log { t0, start, speed } => {
                let dt = ((t - t0) / speed).max(0.0);
                // A corrupt timestamp far in the future must not overflow the Instant.
                start + Duration::from_secs_f64(dt.min(1.0e9))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_clock_runs_at_speed_from_t0() {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_time()
            .build()
            .unwrap();
        rt.block_on(async {
            let c = Clock::log(1000.0, 4.0);
            assert!((c.now() - 1000.0).abs() < 0.05);
            tokio::time::sleep(Duration::from_millis(100)).await;
            let t = c.now();
            assert!((1000.4..1000.8).contains(&t), "{t}");
            let Clock::Log { start, .. } = c else {
                unreachable!()
            };
            assert_eq!(c.due(1004.0), start + Duration::from_secs(1));
            assert_eq!(c.due(900.0), start);
        });
    }
}
