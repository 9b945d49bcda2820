//! Golden files: outputs committed under `tests/golden/` and compared byte for byte (issue 15
//! item 8). A change that moves code must leave them as they are; a change that means to alter an
//! output rewrites them with `BRICKSEG_BLESS=1 cargo test --test golden --test daemon golden`,
//! and the diff of `tests/golden/` shows what it altered. Taken in with `#[path]`.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

/// The folder of golden files.
pub fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden")
}

/// Whether this run rewrites the golden files instead of checking them (`BRICKSEG_BLESS=1`).
/// Never set in CI: `.ci/run` checks them.
pub fn blessing() -> bool {
    std::env::var_os("BRICKSEG_BLESS").is_some_and(|v| v == "1") && std::env::var_os("CI").is_none()
}

/// The golden file `name`'s bytes, or, when blessing, `made` written to it.
pub fn expected(name: &str, made: &[u8]) -> Vec<u8> {
    let path = dir().join(name);
    if blessing() {
        std::fs::create_dir_all(dir()).unwrap();
        std::fs::write(&path, made).unwrap();
        return made.to_vec();
    }
    std::fs::read(&path)
        .unwrap_or_else(|e| panic!("{}: {e} (make it with BRICKSEG_BLESS=1 and commit it)", path.display()))
}
