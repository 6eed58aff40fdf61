//! The command-line tests' helpers: the built binary, what one run of it printed, and the
//! committed scenes' paths (tests/cli.rs, animate.rs, bake.rs, views.rs, validate.rs).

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
