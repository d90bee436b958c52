//! The end-to-end harness: the app on port 0 with a fresh SQLite file in a temp dir, in
//! one of two modes that hand out the same typed client ([`Api`], through `Deref`):
//!
//! - [`TestApp`]: in this process (`Application::build`), for the API suites;
//! - [`TestServer`]: the real `csdlab serve` child process, for what needs a process
//!   (SIGKILL, SIGTERM, restarts, its logs) and for the browser test.

mod client;

use std::ffi::{OsStr, OsString};
use std::io::{BufRead, BufReader};
use std::ops::Deref;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::time::Duration;

use clap::Parser;
use tokio_util::sync::CancellationToken;

use client::Api;

/// How long a server may take to start listening, or to stop: hang guards.
const START_TIMEOUT: Duration = Duration::from_secs(60);
const STOP_TIMEOUT: Duration = Duration::from_secs(60);

/// The `csdlab` flags of a test server on `db` with `extra` flags (e.g. `--workers 1`).
fn serve_args(db: &Path, extra: &[&str]) -> Vec<OsString> {
    let mut args: Vec<OsString> = ["serve", "--listen", "127.0.0.1:0", "--db"]
        .map(OsString::from)
        .into();
    args.push(db.into());
    args.push("--static-dir".into());
    args.push(workspace_root().join("static").into());
    args.extend(extra.iter().map(OsString::from));
    args
}

/// The application in this process, on its own runtime as in the binary, so that the
/// test's runtime (whatever its flavour) and its end do not change how the app runs.
/// Dropping it stops it as SIGTERM does, and waits until it has.
pub struct TestApp {
    api: Api,
    shutdown: CancellationToken,
    stopped: std::sync::mpsc::Receiver<()>,
    thread: Option<std::thread::JoinHandle<()>>,
    _dir: tempfile::TempDir,
}

impl TestApp {
    /// The app on a fresh database with extra `csdlab serve` flags, parsed as the binary
    /// parses them.
    pub async fn spawn(args: &[&str]) -> TestApp {
        let dir = tempfile::tempdir().expect("create a temp dir");
        let db_path = dir.path().join("csdlab.db");
        let argv = std::iter::once(OsString::from("csdlab")).chain(serve_args(&db_path, args));
        let config = match server::config::Cli::try_parse_from(argv) {
            Ok(server::config::Cli {
                command: Some(server::config::Command::Serve(config)),
                ..
            }) => config,
            Ok(cli) => panic!("not a serve command: {cli:?}"),
            Err(error) => panic!("bad serve flags {args:?}: {error}"),
        };
        let (ready_tx, ready) = tokio::sync::oneshot::channel();
        let (stopped_tx, stopped) = std::sync::mpsc::channel();
        let thread = std::thread::spawn(move || {
            let runtime = tokio::runtime::Runtime::new().expect("start the app's runtime");
            runtime.block_on(async move {
                let app = match server::app::Application::build(config).await {
                    Ok(app) => app,
                    Err(error) => {
                        let _ = ready_tx.send(Err(error.to_string()));
                        return;
                    }
                };
                let _ = ready_tx.send(Ok((app.local_addr(), app.shutdown_token())));
                app.run_until_stopped().await.expect("the app serves");
            });
            drop(runtime);
            let _ = stopped_tx.send(());
        });
        let started = tokio::time::timeout(START_TIMEOUT, ready)
            .await
            .expect("the app starts within the hang guard")
            .expect("the app's thread reports its start");
        let (addr, shutdown) = started.unwrap_or_else(|error| panic!("the app failed: {error}"));
        TestApp {
            api: Api::new(format!("http://{addr}")),
            shutdown,
            stopped,
            thread: Some(thread),
            _dir: dir,
        }
    }
}

impl Deref for TestApp {
    type Target = Api;

    fn deref(&self) -> &Api {
        &self.api
    }
}

impl Drop for TestApp {
    fn drop(&mut self) {
        self.shutdown.cancel();
        let stopped = self.stopped.recv_timeout(STOP_TIMEOUT);
        let joined = self.thread.take().map(std::thread::JoinHandle::join);
        if !std::thread::panicking() {
            assert!(
                !matches!(stopped, Err(std::sync::mpsc::RecvTimeoutError::Timeout)),
                "the app did not stop within the hang guard"
            );
            assert!(matches!(joined, Some(Ok(()))), "the app's thread panicked");
        }
    }
}

/// One running `csdlab serve` child process and the temp dir that holds its database
/// and its log.
pub struct TestServer {
    api: Api,
    pub db_path: PathBuf,
    args: Vec<String>,
    child: Option<Child>,
    dir: tempfile::TempDir,
}

impl TestServer {
    /// A server on a fresh database with extra `csdlab serve` flags.
    pub async fn start(args: &[&str]) -> TestServer {
        let dir = tempfile::tempdir().expect("create a temp dir");
        let db_path = dir.path().join("csdlab.db");
        let mut server = TestServer {
            api: Api::new(String::new()),
            db_path,
            args: args.iter().map(|a| a.to_string()).collect(),
            child: None,
            dir,
        };
        server.spawn().await;
        server
    }

    /// SIGKILL: the process gets no chance to clean up.
    pub fn kill(&mut self) {
        if let Some(mut child) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }

    /// SIGTERM, then waits for the process to exit and returns its status.
    pub async fn terminate(&mut self) -> ExitStatus {
        let mut child = self.child.take().expect("the server is running");
        let pid = libc::pid_t::try_from(child.id()).expect("a pid fits pid_t");
        // SAFETY: kill(2) on our own child's pid has no memory-safety preconditions.
        unsafe { libc::kill(pid, libc::SIGTERM) };
        tokio::task::spawn_blocking(move || child.wait().expect("wait for the server"))
            .await
            .expect("the wait task")
    }

    /// Starts the server again on the same database file (a new port); kills it first if
    /// it is still running.
    pub async fn restart(&mut self) {
        self.kill();
        self.spawn().await;
    }

    /// The server's stderr (its logs) so far.
    pub fn logs(&self) -> String {
        std::fs::read_to_string(self.log_path()).unwrap_or_default()
    }

    fn log_path(&self) -> PathBuf {
        self.dir.path().join("server.log")
    }

    async fn spawn(&mut self) {
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(self.log_path())
            .expect("open the server log");
        let extra: Vec<&str> = self.args.iter().map(String::as_str).collect();
        let mut child = Command::new(csdlab_bin())
            .args(serve_args(&self.db_path, &extra))
            .env(
                "RUST_LOG",
                std::env::var("CSDLAB_TEST_LOG").unwrap_or("info".into()),
            )
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(log)
            .spawn()
            .expect("start csdlab serve");
        let stdout = child.stdout.take().expect("piped stdout");
        let (tx, rx) = std::sync::mpsc::channel();
        // The reader keeps draining stdout after the first line so the server never blocks on it.
        std::thread::spawn(move || {
            let mut lines = BufReader::new(stdout).lines();
            if let Some(Ok(line)) = lines.next() {
                let _ = tx.send(line);
            }
            for _ in lines {}
        });
        let line = tokio::task::spawn_blocking(move || rx.recv_timeout(START_TIMEOUT))
            .await
            .expect("the reader task");
        let line = match line {
            Ok(line) => line,
            Err(_) => {
                let _ = child.kill();
                panic!("csdlab serve did not start; its log:\n{}", self.logs());
            }
        };
        let base_url = line
            .strip_prefix("csdlab listening on ")
            .unwrap_or_else(|| panic!("unexpected first line from csdlab serve: {line:?}"))
            .trim()
            .to_string();
        self.api = Api::new(base_url);
        self.child = Some(child);
    }
}

impl Deref for TestServer {
    type Target = Api;

    fn deref(&self) -> &Api {
        &self.api
    }
}

impl Drop for TestServer {
    fn drop(&mut self) {
        self.kill();
        if std::thread::panicking() {
            eprintln!(
                "--- csdlab serve log ({}) ---\n{}",
                self.api.base_url(),
                self.logs()
            );
        }
    }
}

/// The workspace root (the parent of the server package).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("server/ has a parent")
        .to_path_buf()
}

/// The `csdlab` binary cargo built for this test run.
pub fn csdlab_bin() -> &'static Path {
    Path::new(env!("CARGO_BIN_EXE_csdlab"))
}

/// Runs `csdlab {args}` in `dir` to its end.
pub fn csdlab(args: impl IntoIterator<Item = impl AsRef<OsStr>>, dir: &Path) -> Output {
    Command::new(csdlab_bin())
        .args(args)
        .current_dir(dir)
        .output()
        .expect("run csdlab")
}
