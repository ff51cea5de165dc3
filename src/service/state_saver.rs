//! Periodic state saves off the navigator task.
//!
//! Owns when a save runs and where: the navigator task only takes the snapshot
//! (`persistent_state()`, a copy of a few hundred numbers) and checks it; serialising it and
//! the atomic write ([`StateStore::save`]: write, fsync, rename, fsync of the directory) run on
//! tokio's blocking pool. Done inline, the two fsyncs stalled frame processing for as long as
//! the disk took: on an SD card or a network file system that is tens to hundreds of
//! milliseconds, during which the input queue and the socket buffers fill (in the vcan VM,
//! state on the 9p-shared directory, the periodic save was the largest part of canav's p99).
//!
//! At most one save is in flight: when the next interval comes while the disk is still busy
//! with the previous one, that snapshot is skipped (`canav_state_saves_total{result="skipped"}`)
//! rather than queued, since a newer one follows. The final save at shutdown waits for the one
//! in flight and then for itself.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use serde::Serialize;
use tokio::task::JoinHandle;

use super::metrics::{Metrics, ResultLabel};
use super::state::{StateError, StateStore};

pub struct StateSaver {
    store: StateStore,
    name: &'static str,
    metrics: Metrics,
    in_flight: Option<JoinHandle<()>>,
    /// Saves that reached the disk (written, fsync'd, renamed).
    ok: Arc<AtomicU64>,
}

impl StateSaver {
    pub fn new(store: StateStore, name: &'static str, metrics: Metrics) -> Self {
        Self {
            store,
            name,
            metrics,
            in_flight: None,
            ok: Arc::new(AtomicU64::new(0)),
        }
    }

    pub fn store(&self) -> &StateStore {
        &self.store
    }

    /// Saves that completed successfully so far.
    pub fn saves_ok(&self) -> u64 {
        self.ok.load(Ordering::Relaxed)
    }

    /// Starts writing `state` in the background and returns at once. `checked` is the
    /// snapshot's range check (a state the next start would refuse is not written over the
    /// last good one). Skipped, and counted, while the previous save is still running.
    pub fn save_in_background<S>(&mut self, state: S, checked: Result<(), String>)
    where
        S: Serialize + Send + 'static,
    {
        if self.in_flight.as_ref().is_some_and(|h| !h.is_finished()) {
            self.count("skipped");
            tracing::debug!("previous state save still running; this one is skipped");
            return;
        }
        let job = self.job(state, checked);
        self.in_flight = Some(tokio::task::spawn_blocking(job));
    }

    /// Waits for the save in flight, then writes `state` and waits for that too.
    pub async fn save_and_wait<S>(&mut self, state: S, checked: Result<(), String>)
    where
        S: Serialize + Send + 'static,
    {
        if let Some(h) = self.in_flight.take() {
            let _ = h.await;
        }
        let job = self.job(state, checked);
        if let Err(e) = tokio::task::spawn_blocking(job).await {
            tracing::error!(error = %e, "the final state save did not run");
        }
    }

    fn count(&self, result: &str) {
        self.metrics
            .state_saves
            .get_or_create(&ResultLabel {
                result: result.into(),
            })
            .inc();
    }

    fn job<S>(&self, state: S, checked: Result<(), String>) -> impl FnOnce() + Send + 'static
    where
        S: Serialize + Send + 'static,
    {
        let (store, name, metrics, ok) = (
            self.store.clone(),
            self.name,
            self.metrics.clone(),
            self.ok.clone(),
        );
        move || {
            let saved = checked
                .map_err(|reason| StateError::Corrupt {
                    path: store.path(name),
                    reason: format!("not saved: {reason}"),
                })
                .and_then(|()| store.save(name, &state, super::now_unix()));
            let result = match saved {
                Ok(()) => {
                    ok.fetch_add(1, Ordering::Relaxed);
                    "ok"
                }
                Err(e) => {
                    tracing::error!(error = %e, "saving navigator state failed");
                    "error"
                }
            };
            metrics
                .state_saves
                .get_or_create(&ResultLabel {
                    result: result.into(),
                })
                .inc();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Serialize)]
    struct S {
        x: f64,
    }

    fn saves(m: &Metrics, result: &str) -> u64 {
        m.state_saves
            .get_or_create(&ResultLabel {
                result: result.into(),
            })
            .get()
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 1)]
    async fn background_save_reaches_disk_and_bad_state_is_not_written() {
        let dir = tempfile::tempdir().unwrap();
        let (m, _r) = Metrics::new();
        let mut s = StateSaver::new(StateStore::new(dir.path()), "nav", m.clone());
        s.save_in_background(S { x: 1.5 }, Ok(()));
        s.save_and_wait(S { x: 2.5 }, Ok(())).await;
        assert_eq!(s.saves_ok(), 2);
        let v: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.path().join("nav.json")).unwrap()).unwrap();
        assert_eq!(v["state"]["x"].as_f64(), Some(2.5));
        // A snapshot that fails its check leaves the last good file in place.
        s.save_and_wait(S { x: f64::NAN }, Err("x is NaN".into()))
            .await;
        assert_eq!((s.saves_ok(), saves(&m, "error")), (2, 1));
        let v: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.path().join("nav.json")).unwrap()).unwrap();
        assert_eq!(v["state"]["x"].as_f64(), Some(2.5));
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 1)]
    async fn a_save_while_one_is_in_flight_is_skipped() {
        let dir = tempfile::tempdir().unwrap();
        let (m, _r) = Metrics::new();
        let mut s = StateSaver::new(StateStore::new(dir.path()), "nav", m.clone());
        // Holds the blocking pool's first job until released, so the second request finds
        // it still running.
        let (tx, rx) = std::sync::mpsc::channel::<()>();
        s.in_flight = Some(tokio::task::spawn_blocking(move || {
            let _ = rx.recv();
        }));
        s.save_in_background(S { x: 1.0 }, Ok(()));
        assert_eq!(saves(&m, "skipped"), 1);
        tx.send(()).unwrap();
        s.save_and_wait(S { x: 3.0 }, Ok(())).await;
        assert_eq!(s.saves_ok(), 1);
    }
}
