//! The command-line tests' helpers: the built binary, what one run of it printed, and the
//! committed scenes' paths (tests/cli.rs, animate.rs, bake.rs, views.rs, validate.rs).

use std::path::{Path, PathBuf};
use std::process::Command;

/// The gpurad binary cargo built for these tests.
pub fn gpurad() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gpurad"))
}

/// Run to the end: (exit code, or -1 when a signal ended it; stdout; stderr).
pub fn run(cmd: &mut Command) -> (i32, String, String) {
    let out = cmd.output().expect("run gpurad");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The path of `scenes/NAME`.
pub fn scene(name: &str) -> String {
    format!("{}/scenes/{name}", env!("CARGO_MANIFEST_DIR"))
}

/// An empty folder of this process's for test `name`'s files.
pub fn scratch_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("gpurad-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The JSON a run wrote to `path`.
pub fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}
