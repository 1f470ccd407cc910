//! The cell's processes on one machine: the UR controller simulator with its
//! camera, and the four services, each the real binary on a loopback port of its
//! own, with its state (SQLite databases, artifact folders) and its log under one
//! folder. What the binaries print beyond their first line goes to their logs.

use anyhow::{anyhow, bail, Context, Result};
use std::fs::File;
use std::io::{BufRead, BufReader, Write};
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Where the binaries are and what the cell is made of.
#[derive(Clone, Debug)]
pub struct StackOptions {
    /// The folder holding `ur-sim`, `teach-store`, `training-service`,
    /// `pose-service` and `motion-orchestrator` (cargo's target/debug).
    pub bin_dir: PathBuf,
    /// Databases, artifacts and logs go here.
    pub state_dir: PathBuf,
    /// The data set folder whose object and platform the simulated camera sees.
    pub scene: PathBuf,
    /// The loopback address the simulator serves the controller's standard ports on
    /// (RTDE 30004, dashboard 29999, script 30001-30003): one per cell running side
    /// by side, e.g. 127.0.0.2.
    pub robot_host: String,
    /// The orchestrator's extra flags (speeds, limits).
    pub orchestrator_args: Vec<String>,
}

/// One running binary; killed when dropped.
pub struct Process {
    pub name: String,
    child: Child,
    /// HOST:PORT it serves gRPC on.
    pub addr: String,
    args: Vec<String>,
    binary: PathBuf,
    log: PathBuf,
}

impl Process {
    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    pub fn log(&self) -> &Path {
        &self.log
    }

    /// Starts `binary` with `args`; a service prints "NAME listening on HOST:PORT"
    /// first, which gives its address; `addr` is used where it does not (ur-sim).
    fn spawn(binary: &Path, name: &str, args: &[String], addr: Option<&str>, logs: &Path) -> Result<Self> {
        let log = logs.join(format!("{name}.log"));
        let file = File::options().create(true).append(true).open(&log).with_context(|| log.display().to_string())?;
        let mut child = Command::new(binary)
            .args(args)
            // Per-call lines of the pose service and the teach store (with the
            // call's trace id) besides everything at INFO.
            .env("PR3_LOG", "info,pose_service=debug,teach_store=debug")
            .stdout(Stdio::piped())
            .stderr(file.try_clone()?)
            .spawn()
            .with_context(|| format!("cannot start {}", binary.display()))?;
        let mut stdout = BufReader::new(child.stdout.take().expect("piped stdout"));
        let addr = match addr {
            Some(addr) => addr.to_owned(),
            None => {
                let mut line = String::new();
                stdout.read_line(&mut line)?;
                let prefix = format!("{name} listening on ");
                match line.trim().strip_prefix(&prefix) {
                    Some(addr) => addr.to_owned(),
                    None => {
                        let _ = child.kill();
                        bail!("{name} did not start (its first line: {line:?}); see {}", log.display())
                    }
                }
            }
        };
        // The rest of stdout into the log, so a later print never meets a closed pipe.
        let mut sink = file;
        std::thread::spawn(move || {
            for line in stdout.lines().map_while(Result::ok) {
                let _ = writeln!(sink, "{line}");
            }
        });
        Ok(Self { name: name.into(), child, addr, args: args.to_vec(), binary: binary.to_owned(), log })
    }

    /// Whether the process has exited (and how).
    pub fn exited(&mut self) -> Option<std::process::ExitStatus> {
        self.child.try_wait().ok().flatten()
    }

    /// Kills the process (SIGKILL: a crash, nothing drained) and waits for it.
    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// Starts the same binary again with the same flags (its `--listen` names the
    /// port it had, so clients reconnect to the same address).
    pub fn restart(&mut self) -> Result<()> {
        self.kill();
        let logs = self.log.parent().expect("a log folder").to_owned();
        let again = Self::spawn(&self.binary, &self.name, &self.args, None, &logs)?;
        drop(std::mem::replace(self, again));
        Ok(())
    }
}

impl Drop for Process {
    fn drop(&mut self) {
        self.kill();
    }
}

/// A free loopback port (bound and released: another process could take it in
/// between, which on a test machine does not happen in practice).
fn free_port() -> Result<u16> {
    Ok(TcpListener::bind("127.0.0.1:0")?.local_addr()?.port())
}

/// The simulator and the four services, up.
pub struct Stack {
    pub sim: Process,
    pub teach_store: Process,
    pub training: Process,
    pub pose: Process,
    pub orchestrator: Process,
    pub options: StackOptions,
}

impl Stack {
    pub fn start(options: &StackOptions) -> Result<Self> {
        let state = &options.state_dir;
        let logs = state.join("logs");
        std::fs::create_dir_all(&logs).with_context(|| logs.display().to_string())?;
        let binary = |name: &str| -> Result<PathBuf> {
            let path = options.bin_dir.join(name);
            if !path.is_file() {
                bail!("{} is missing: build the workspace first (cargo build --workspace)", path.display());
            }
            Ok(path)
        };
        let s = |parts: &[&str]| parts.iter().map(|p| p.to_string()).collect::<Vec<_>>();
        let at = |name: &str| state.join(name).display().to_string();
        let sqlite = |name: &str| format!("sqlite:{}", at(name));

        let camera_port = free_port()?;
        let sim_args = s(&[
            "--bind",
            &options.robot_host,
            "--scene",
            &options.scene.display().to_string(),
            "--grpc-port",
            &camera_port.to_string(),
        ]);
        let camera = format!("{}:{camera_port}", options.robot_host);
        let sim = Process::spawn(&binary("ur-sim")?, "ur-sim", &sim_args, Some(&camera), &logs)?;

        // The teach store on a port chosen here, so that a restart keeps it.
        let teach_args = s(&[
            "--listen",
            &format!("127.0.0.1:{}", free_port()?),
            "--database",
            &sqlite("teach.db"),
            "--artifacts",
            &at("teach-artifacts"),
        ]);
        let teach_store = Process::spawn(&binary("teach-store")?, "teach-store", &teach_args, None, &logs)?;
        // The training and pose services share the model registry and its artifacts:
        // what a job registers is what the pose service serves.
        let registry = s(&["--database", &sqlite("registry.db"), "--artifacts", &at("artifacts")]);
        let mut training_args = s(&["--listen", "127.0.0.1:0", "--work-dir", &at("jobs")]);
        training_args.extend(registry.iter().cloned());
        let training = Process::spawn(&binary("training-service")?, "training-service", &training_args, None, &logs)?;
        let mut pose_args = s(&["--listen", "127.0.0.1:0"]);
        pose_args.extend(registry);
        let pose = Process::spawn(&binary("pose-service")?, "pose-service", &pose_args, None, &logs)?;
        let mut orchestrator_args = s(&[
            "--listen",
            "127.0.0.1:0",
            "--robot",
            &options.robot_host,
            "--camera",
            &camera,
            "--pose-service",
            &pose.url(),
            "--teach-store",
            &teach_store.url(),
            "--database",
            &sqlite("runs.db"),
            "--artifacts",
            &at("run-images"),
        ]);
        orchestrator_args.extend(options.orchestrator_args.iter().cloned());
        let orchestrator =
            Process::spawn(&binary("motion-orchestrator")?, "motion-orchestrator", &orchestrator_args, None, &logs)?;
        Ok(Self { sim, teach_store, training, pose, orchestrator, options: options.clone() })
    }

    /// Every process, for a check that none has died.
    pub fn check_alive(&mut self) -> Result<()> {
        for p in [&mut self.sim, &mut self.teach_store, &mut self.training, &mut self.pose, &mut self.orchestrator] {
            if let Some(status) = p.exited() {
                return Err(anyhow!("{} exited ({status}); see {}", p.name, p.log.display()));
            }
        }
        Ok(())
    }
}

/// Waits until `probe` succeeds, up to `within`.
pub async fn until<T, F, Fut>(what: &str, within: Duration, mut probe: F) -> Result<T>
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = Result<T>>,
{
    let started = Instant::now();
    loop {
        match probe().await {
            Ok(value) => return Ok(value),
            Err(e) if started.elapsed() > within => return Err(e.context(format!("{what} (waited {within:?})"))),
            Err(_) => tokio::time::sleep(Duration::from_millis(50)).await,
        }
    }
}
