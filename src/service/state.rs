//! Persistent calibration state on disk (gyro bias, odometer scale, magnetometer calibration,
//! later the radar and FOS models): whatever `Navigator::persistent_state()` returns.
//!
//! Owns the file format and the crash-safety of the state directory, nothing about what the
//! state means. A save is atomic: the JSON is written to a temporary file in the same
//! directory, fsync'd, renamed over the old file, and the directory is fsync'd, so after a
//! power cut the file is either the old or the new version, never a torn mix. A file that does
//! not parse (or has another format/version) is reported as [`StateError::Corrupt`]; the
//! service then moves it aside (`*.corrupt`) for inspection and starts from defaults.

use std::fs::{self, File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// Identifies our files and lets a future format change be detected instead of misread.
const FORMAT: &str = "canav-state";
const VERSION: u32 = 1;

#[derive(Debug, thiserror::Error)]
pub enum StateError {
    #[error("state I/O on {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("state file {path} is corrupt: {reason}")]
    Corrupt { path: PathBuf, reason: String },
    #[error("cannot serialize state: {0}")]
    Serialize(serde_json::Error),
}

#[derive(Serialize)]
struct EnvelopeOut<'a, T> {
    format: &'a str,
    version: u32,
    saved_unix: f64,
    state: &'a T,
}

#[derive(Deserialize)]
struct EnvelopeIn<T> {
    format: String,
    version: u32,
    state: T,
}

/// Reads a saved navigator state as `canav replay --state-in` takes it: either the bare state
/// (the `nav_state.json` a replay writes) or the file `canav run` keeps in its state directory
/// (this module's envelope, `{"format":"canav-state","version":1,"saved_unix":..,"state":{..}}`).
/// Every field is range-checked ([`crate::nav::saved_state`]); the error names the field.
pub fn parse_nav_state(bytes: &[u8]) -> Result<crate::nav::FusionState, String> {
    let value: serde_json::Value =
        serde_json::from_slice(bytes).map_err(|e| format!("not a saved navigator state: {e}"))?;
    let state = match value.as_object().and_then(|o| o.get("format")) {
        Some(format) => {
            let env: EnvelopeIn<crate::nav::FusionState> = serde_json::from_slice(bytes)
                .map_err(|e| format!("not a canav state file: {e}"))?;
            if env.format != FORMAT || env.version != VERSION {
                return Err(format!(
                    "format {format} version {} (expected {FORMAT:?} {VERSION})",
                    env.version
                ));
            }
            env.state
        }
        None => serde_json::from_slice(bytes)
            .map_err(|e| format!("not a saved navigator state: {e}"))?,
    };
    state.validate().map_err(|e| e.to_string())?;
    Ok(state)
}

/// A directory of named state files (`<name>.json`).
#[derive(Debug, Clone)]
pub struct StateStore {
    dir: PathBuf,
}

impl StateStore {
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self { dir: dir.into() }
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.join(format!("{name}.json"))
    }

    /// `Ok(None)` when there is no saved state yet.
    pub fn load<T: DeserializeOwned>(&self, name: &str) -> Result<Option<T>, StateError> {
        let path = self.path(name);
        let bytes = match fs::read(&path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(source) => return Err(StateError::Io { path, source }),
        };
        let env: EnvelopeIn<T> =
            serde_json::from_slice(&bytes).map_err(|e| StateError::Corrupt {
                path: path.clone(),
                reason: e.to_string(),
            })?;
        if env.format != FORMAT || env.version != VERSION {
            return Err(StateError::Corrupt {
                path,
                reason: format!(
                    "format {:?} version {} (expected {FORMAT:?} {VERSION})",
                    env.format, env.version
                ),
            });
        }
        Ok(Some(env.state))
    }

    /// Atomically replaces `<name>.json` (temp file + fsync + rename + fsync of the directory).
    pub fn save<T: Serialize>(
        &self,
        name: &str,
        state: &T,
        saved_unix: f64,
    ) -> Result<(), StateError> {
        let io = |path: &Path| {
            let path = path.to_owned();
            move |source| StateError::Io { path, source }
        };
        fs::create_dir_all(&self.dir).map_err(io(&self.dir))?;
        let json = serde_json::to_vec_pretty(&EnvelopeOut {
            format: FORMAT,
            version: VERSION,
            saved_unix,
            state,
        })
        .map_err(StateError::Serialize)?;
        let path = self.path(name);
        // Same directory, so the rename cannot cross filesystems; pid-unique so two processes
        // writing at once do not interleave bytes in one temp file.
        let tmp = self
            .dir
            .join(format!(".{name}.json.tmp.{}", std::process::id()));
        let write = || -> std::io::Result<()> {
            let mut f = OpenOptions::new()
                .write(true)
                .create(true)
                .truncate(true)
                .open(&tmp)?;
            f.write_all(&json)?;
            f.sync_all()?;
            Ok(())
        };
        if let Err(e) = write() {
            let _ = fs::remove_file(&tmp);
            return Err(StateError::Io {
                path: tmp,
                source: e,
            });
        }
        fs::rename(&tmp, &path).map_err(io(&path))?;
        // The rename is only durable once the directory entry is on disk.
        File::open(&self.dir)
            .and_then(|d| d.sync_all())
            .map_err(io(&self.dir))?;
        Ok(())
    }

    /// Moves a corrupt file aside so it is kept for inspection and not read again.
    pub fn quarantine(&self, name: &str) -> Result<PathBuf, StateError> {
        let path = self.path(name);
        let aside = self.dir.join(format!("{name}.json.corrupt"));
        fs::rename(&path, &aside).map_err(|source| StateError::Io { path, source })?;
        Ok(aside)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    struct Calib {
        gyro_bias_rps: f64,
        odo_scale: f64,
        mag_offset: [f64; 3],
    }

    fn sample() -> Calib {
        Calib {
            gyro_bias_rps: -1.25e-4,
            odo_scale: 1.0123,
            mag_offset: [12.5, -3.0, 40.25],
        }
    }

    #[test]
    fn missing_file_is_none_and_roundtrip_is_exact() {
        let dir = tempfile::tempdir().unwrap();
        let store = StateStore::new(dir.path().join("sub/dir"));
        assert!(store.load::<Calib>("nav").unwrap().is_none());
        store.save("nav", &sample(), 1.7e9).unwrap();
        assert_eq!(store.load::<Calib>("nav").unwrap(), Some(sample()));
        // A second save replaces, and leaves no temp files behind.
        let mut c2 = sample();
        c2.odo_scale = 0.99;
        store.save("nav", &c2, 1.7e9 + 1.0).unwrap();
        assert_eq!(store.load::<Calib>("nav").unwrap(), Some(c2));
        let names: Vec<_> = fs::read_dir(store.dir())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("nav.json")]);
    }

    #[test]
    fn truncated_garbage_and_foreign_files_are_corrupt_not_panics() {
        let dir = tempfile::tempdir().unwrap();
        let store = StateStore::new(dir.path());
        store.save("nav", &sample(), 0.0).unwrap();
        let full = fs::read(store.path("nav")).unwrap();
        // Every proper prefix of a valid file (what a torn non-atomic write would leave).
        for cut in [0, 1, full.len() / 3, full.len() / 2, full.len() - 2] {
            fs::write(store.path("nav"), &full[..cut]).unwrap();
            assert!(
                matches!(store.load::<Calib>("nav"), Err(StateError::Corrupt { .. })),
                "cut {cut}"
            );
        }
        fs::write(store.path("nav"), [0xff, 0xfe, 0x00, 0x42]).unwrap();
        assert!(matches!(
            store.load::<Calib>("nav"),
            Err(StateError::Corrupt { .. })
        ));
        // Valid JSON of the wrong shape, and another format version.
        fs::write(
            store.path("nav"),
            br#"{"format":"canav-state","version":1,"state":{"x":1}}"#,
        )
        .unwrap();
        assert!(matches!(
            store.load::<Calib>("nav"),
            Err(StateError::Corrupt { .. })
        ));
        let v2 = String::from_utf8(full.clone())
            .unwrap()
            .replace("\"version\": 1", "\"version\": 2");
        fs::write(store.path("nav"), v2).unwrap();
        assert!(matches!(
            store.load::<Calib>("nav"),
            Err(StateError::Corrupt { .. })
        ));
        // Quarantine moves it aside; then the store behaves as fresh and saves again.
        let aside = store.quarantine("nav").unwrap();
        assert!(aside.exists());
        assert!(store.load::<Calib>("nav").unwrap().is_none());
        store.save("nav", &sample(), 0.0).unwrap();
        assert_eq!(store.load::<Calib>("nav").unwrap(), Some(sample()));
    }

    /// `--state-in` takes both the bare `nav_state.json` of a replay and the file `canav run`
    /// keeps (it used to ignore the wrapper silently: every field missing, so all defaults).
    #[test]
    fn nav_state_reads_both_formats_and_refuses_out_of_range_fields() {
        use crate::nav::{FusionState, NavState};
        let st = FusionState {
            ekf1: NavState {
                gyro_bias_rps: Some(-3e-4),
                odo_scale: Some(1.02),
                mag_calibration: Some(Default::default()),
                ..NavState::default()
            },
            ..FusionState::default()
        };
        let bare = serde_json::to_vec_pretty(&st).unwrap();
        // Debug images: the calibration's NaN fields compare unequal under PartialEq.
        let image = |s: &FusionState| format!("{s:?}");
        assert_eq!(image(&parse_nav_state(&bare).unwrap()), image(&st));
        let dir = tempfile::tempdir().unwrap();
        let store = StateStore::new(dir.path());
        store.save("nav", &st, 1.7e9).unwrap();
        let wrapped = fs::read(store.path("nav")).unwrap();
        let back = parse_nav_state(&wrapped).unwrap();
        assert_eq!(image(&back), image(&st));
        assert_eq!(back.ekf1.gyro_bias_rps, Some(-3e-4));

        let e = parse_nav_state(br#"{"gyro_bias_rps": 1e308}"#).unwrap_err();
        assert!(
            e.contains("gyro_bias_rps = 1e308 is outside [-0.1, 0.1] rad/s"),
            "{e}"
        );
        let e =
            parse_nav_state(br#"{"format":"canav-state","version":1,"state":{"odo_scale":-1}}"#)
                .unwrap_err();
        assert!(e.contains("odo_scale = -1"), "{e}");
        let e = parse_nav_state(br#"{"format":"other","version":1,"state":{}}"#).unwrap_err();
        assert!(e.contains("expected \"canav-state\" 1"), "{e}");
        assert!(parse_nav_state(b"{\"gyro_bias_rps\": ").is_err());
    }

    #[test]
    fn failed_save_keeps_the_previous_file_intact() {
        let dir = tempfile::tempdir().unwrap();
        let store = StateStore::new(dir.path());
        store.save("nav", &sample(), 0.0).unwrap();
        let mut newer = sample();
        newer.odo_scale = 1.5;
        // Make the temp-file write fail: a directory sits where the temp file would go.
        let tmp = dir
            .path()
            .join(format!(".nav.json.tmp.{}", std::process::id()));
        fs::create_dir(&tmp).unwrap();
        assert!(matches!(
            store.save("nav", &newer, 1.0),
            Err(StateError::Io { .. })
        ));
        assert_eq!(store.load::<Calib>("nav").unwrap(), Some(sample()));
    }
}
