//! Helpers shared by the integration tests that read repository and shared/ files.

use std::path::PathBuf;

/// The crate root (repository checkout).
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A file under the project's `shared/` folder (fixtures that may not be copied into the repo,
/// such as the GPL Honda log): `$CANAV_SHARED`, then `<crate>/../shared` (CI), then
/// `/work/shared`. `None` when absent, so the calling test can skip.
pub fn shared_file(rel: &str) -> Option<PathBuf> {
    let mut cands: Vec<PathBuf> = Vec::new();
    if let Ok(s) = std::env::var("CANAV_SHARED") {
        cands.push(PathBuf::from(s).join(rel));
    }
    cands.push(root().join("../shared").join(rel));
    cands.push(PathBuf::from("/work/shared").join(rel));
    cands.into_iter().find(|p| p.exists())
}
