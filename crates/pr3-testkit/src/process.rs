//! Real service processes and the real grpcurl, for the tests that drive a
//! service's binary the way an integrator does.

use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Child, Command, Stdio};

/// grpcurl 1.8.6 as `scripts/setup` links it.
pub const GRPCURL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../.venv-ur/grpcurl");

/// A service binary started with `--listen 127.0.0.1:0`, killed (SIGKILL) when
/// dropped.
pub struct ServiceProcess {
    pub child: Child,
    /// HOST:PORT, as the service printed it.
    pub addr: String,
}

impl ServiceProcess {
    /// Starts `binary` (named `name` in its first stdout line, "NAME listening on
    /// HOST:PORT") with `args` after `--listen 127.0.0.1:0`, logging warnings only,
    /// its state under `state_dir`.
    pub fn start(binary: &Path, name: &str, args: &[&str], state_dir: &Path) -> Self {
        let mut child = Command::new(binary)
            .args(["--listen", "127.0.0.1:0"])
            .args(args)
            .env("PR3_LOG", "warn")
            .env("PR3_STATE_DIR", state_dir)
            .stdout(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("{} does not start: {e}", binary.display()));
        let mut line = String::new();
        BufReader::new(child.stdout.take().expect("piped stdout")).read_line(&mut line).expect("its first line");
        let prefix = format!("{name} listening on ");
        let addr = line.trim().strip_prefix(&prefix).unwrap_or_else(|| panic!("{line:?}")).to_owned();
        Self { child, addr }
    }

    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }
}

impl Drop for ServiceProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Runs grpcurl with `args` (and `stdin`), returning (success, stdout, stderr).
pub fn grpcurl(args: &[&str], stdin: Option<&str>) -> (bool, String, String) {
    let mut child = Command::new(GRPCURL)
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot run {GRPCURL} ({e}): run scripts/setup, which installs grpcurl"));
    if let Some(text) = stdin {
        child.stdin.take().expect("piped stdin").write_all(text.as_bytes()).expect("grpcurl reads its input");
    }
    drop(child.stdin.take());
    let out = child.wait_with_output().expect("grpcurl ends");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The `pr3` binary beside a test's own binaries (`cargo test --workspace` builds it).
pub fn pr3_binary(beside: &Path) -> std::path::PathBuf {
    let pr3 = beside.with_file_name("pr3");
    assert!(
        pr3.is_file(),
        "{} is missing: `cargo test --workspace` builds it (or `cargo build -p pr3-cli`)",
        pr3.display()
    );
    pr3
}
