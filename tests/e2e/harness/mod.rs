//! The end-to-end harness: the app on port 0 with a fresh database ([`TestDb`]: a SQLite
//! file in a temp dir, or a PostgreSQL database in a throwaway cluster, by the test
//! binary's [`crate::BACKEND`]), in one of two modes that hand out the same typed client
//! ([`Api`], through `Deref`):
//!
//! - [`TestApp`]: in this process (`Application::build`), for the API suites;
//! - [`TestServer`]: the real `csdlab serve` child process, for what needs a process
//!   (SIGKILL, SIGTERM, restarts, its logs) and for the browser test.
//!
//! Authentication is on, as in production: before the app starts, the harness makes the
//! admin `tester` and a token for it with `csdlab token create`, and the client it hands
//! out sends that token on every request. [`TestApp::user`] / [`TestServer::user`] make
//! clients for other principals (the same command, which works while the server runs:
//! SQLite in WAL mode, or PostgreSQL), [`client::Api::anonymous`] one with no
//! credentials at all.

pub mod client;
pub mod db;
pub mod postgres;

use std::ffi::{OsStr, OsString};
use std::io::{BufRead, BufReader};
use std::ops::Deref;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::time::Duration;

use clap::Parser;
use tokio_util::sync::CancellationToken;

pub use client::Api;
pub use db::{Backend, TestDb, sqlite_only};
pub use postgres::PgCluster;

/// How long a server may take to start listening, or to stop: hang guards.
const START_TIMEOUT: Duration = Duration::from_secs(60);
const STOP_TIMEOUT: Duration = Duration::from_secs(60);

/// The admin every test acts as unless it asks for another principal.
pub const ADMIN: &str = "tester";

/// `csdlab token create --db {db} --user {user} --role {role} {extra}`, which must
/// succeed and print only the token; returns it.
pub fn create_token(db: &TestDb, user: &str, role: &str, extra: &[&str]) -> String {
    let mut args: Vec<OsString> = vec!["token".into(), "create".into(), "--db".into()];
    args.push(db.arg());
    args.extend(["--user", user, "--role", role].map(OsString::from));
    args.extend(extra.iter().map(OsString::from));
    let output = csdlab(&args, db.dir());
    assert!(
        output.status.success(),
        "csdlab token create {args:?}: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let stdout = String::from_utf8(output.stdout).expect("the token is text");
    let token = stdout.trim();
    assert!(
        token.starts_with("csdlab_") && !token.contains(char::is_whitespace),
        "csdlab token create prints only the token: {stdout:?}"
    );
    token.to_string()
}

/// `csdlab users add {name} --db {db} --role {role}`, with `--password-stdin` fed
/// `password` if one is given; must succeed.
pub fn add_user(db: &TestDb, name: &str, role: &str, password: Option<&str>) {
    use std::io::Write;
    let mut command = Command::new(csdlab_bin());
    command
        .args(["users", "add", name, "--role", role, "--db"])
        .arg(db.arg())
        .current_dir(db.dir())
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    if password.is_some() {
        command.arg("--password-stdin");
    }
    let mut child = command.spawn().expect("run csdlab users add");
    let mut stdin = child.stdin.take().expect("piped stdin");
    if let Some(password) = password {
        writeln!(stdin, "{password}").expect("write the password");
    }
    drop(stdin);
    let output = child.wait_with_output().expect("wait for csdlab users add");
    assert!(
        output.status.success(),
        "csdlab users add {name}: {}",
        String::from_utf8_lossy(&output.stderr)
    );
}

/// A client of `api`'s server as `user` with `role` (created if absent), by a fresh
/// token from the command line.
async fn principal(api: &Api, db: &TestDb, user: &str, role: &str) -> Api {
    let (db, user, role) = (db.clone(), user.to_string(), role.to_string());
    let token = tokio::task::spawn_blocking(move || create_token(&db, &user, &role, &[]))
        .await
        .expect("the token task");
    api.with_token(&token)
}

/// [`add_user`] on a blocking thread, so that an in-process app keeps serving meanwhile.
async fn add_user_off_runtime(db: &TestDb, name: &str, role: &str, password: Option<&str>) {
    let (db, name, role) = (db.clone(), name.to_string(), role.to_string());
    let password = password.map(str::to_string);
    tokio::task::spawn_blocking(move || add_user(&db, &name, &role, password.as_deref()))
        .await
        .expect("the users add task");
}

/// The admin `tester`'s token on the database `db` (made before the app starts), made
/// off the runtime.
async fn admin_token(db: &TestDb) -> String {
    let db = db.clone();
    tokio::task::spawn_blocking(move || create_token(&db, ADMIN, "admin", &["--name", "e2e"]))
        .await
        .expect("the token task")
}

/// The `csdlab` flags of a test server on `db` with `extra` flags (e.g. `--workers 1`);
/// the workspace's `static/` unless `extra` gives a `--static-dir`.
fn serve_args(db: &TestDb, extra: &[&str]) -> Vec<OsString> {
    let mut args: Vec<OsString> = ["serve", "--listen", "127.0.0.1:0", "--db"]
        .map(OsString::from)
        .into();
    args.push(db.arg());
    if !extra.contains(&"--static-dir") {
        args.push("--static-dir".into());
        args.push(workspace_root().join("static").into());
    }
    args.extend(extra.iter().map(OsString::from));
    args
}

/// The application in this process, on its own runtime as in the binary, so that the
/// test's runtime (whatever its flavour) and its end do not change how the app runs.
/// Dropping it stops it as SIGTERM does, and waits until it has.
pub struct TestApp {
    api: Api,
    pub db: TestDb,
    shutdown: CancellationToken,
    stopped: std::sync::mpsc::Receiver<()>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl TestApp {
    /// The app on a fresh database with extra `csdlab serve` flags, parsed as the binary
    /// parses them.
    pub async fn spawn(args: &[&str]) -> TestApp {
        let db = TestDb::fresh();
        let token = admin_token(&db).await;
        let argv = std::iter::once(OsString::from("csdlab")).chain(serve_args(&db, args));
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
            api: Api::new(format!("http://{addr}")).with_token(&token),
            db,
            shutdown,
            stopped,
            thread: Some(thread),
        }
    }

    /// A client as `user` with `role` (`viewer`, `editor`, `admin`), made if absent.
    pub async fn user(&self, user: &str, role: &str) -> Api {
        principal(&self.api, &self.db, user, role).await
    }

    /// `csdlab users add` on this app's database.
    pub async fn add_user(&self, name: &str, role: &str, password: Option<&str>) {
        add_user_off_runtime(&self.db, name, role, password).await;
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

/// One running `csdlab serve` child process and its database, in whose temp dir its log
/// is.
pub struct TestServer {
    api: Api,
    pub db: TestDb,
    args: Vec<String>,
    child: Option<Child>,
    /// The lines of its stdout after the first (`csdlab listening on …`).
    stdout: tokio::sync::Mutex<tokio::sync::mpsc::UnboundedReceiver<String>>,
}

impl TestServer {
    /// A server on a fresh database with extra `csdlab serve` flags; its client is the
    /// admin `tester`.
    pub async fn start(args: &[&str]) -> TestServer {
        TestServer::start_in(TestDb::fresh(), args).await
    }

    /// A server on the empty database `db` (e.g. in a cluster the test owns) with extra
    /// `csdlab serve` flags; its client is the admin `tester`.
    pub async fn start_in(db: TestDb, args: &[&str]) -> TestServer {
        let token = admin_token(&db).await;
        TestServer::start_on(db, Api::new(String::new()).with_token(&token), args).await
    }

    /// A server on an empty database (no user at all) with extra `csdlab serve` flags;
    /// its client is anonymous.
    pub async fn start_empty(args: &[&str]) -> TestServer {
        TestServer::start_on(TestDb::fresh(), Api::new(String::new()), args).await
    }

    /// A server on a copy of the database `db` (e.g. a backup, or one a stopped server
    /// used) with extra `csdlab serve` flags; its client is `client`'s principal, whose
    /// credentials the database holds.
    pub async fn start_from(db: &TestDb, client: &Api, args: &[&str]) -> TestServer {
        TestServer::start_on(db.copy(), client.at(String::new()), args).await
    }

    async fn start_on(db: TestDb, api: Api, args: &[&str]) -> TestServer {
        let mut server = TestServer {
            api,
            db,
            args: args.iter().map(|a| a.to_string()).collect(),
            child: None,
            stdout: tokio::sync::Mutex::new(tokio::sync::mpsc::unbounded_channel().1),
        };
        server.spawn().await;
        server
    }

    /// The next line the server prints on stdout after its `csdlab listening on` line,
    /// waiting up to `timeout` (a hang guard); `None` if there is none by then.
    pub async fn next_stdout_line(&self, timeout: Duration) -> Option<String> {
        let mut lines = self.stdout.lock().await;
        tokio::time::timeout(timeout, lines.recv())
            .await
            .ok()
            .flatten()
    }

    /// A client as `user` with `role` (`viewer`, `editor`, `admin`), made if absent.
    pub async fn user(&self, user: &str, role: &str) -> Api {
        principal(&self.api, &self.db, user, role).await
    }

    /// `csdlab users add` on this server's database.
    pub async fn add_user(&self, name: &str, role: &str, password: Option<&str>) {
        add_user_off_runtime(&self.db, name, role, password).await;
    }

    /// `csdlab login-link --db DB --user {user} --public-url {base_url}`: a one-time
    /// login link for the page (e.g. for a browser).
    pub fn login_link(&self, user: &str) -> String {
        let mut args: Vec<OsString> = ["login-link", "--user", user, "--public-url"]
            .map(OsString::from)
            .into();
        args.push(self.api.base_url().into());
        args.push("--db".into());
        args.push(self.db.arg());
        let output = csdlab(&args, self.db.dir());
        assert!(
            output.status.success(),
            "csdlab login-link: {}",
            String::from_utf8_lossy(&output.stderr)
        );
        String::from_utf8(output.stdout)
            .expect("the link is text")
            .trim()
            .to_string()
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

    /// Starts the server again on the same database (a new port); kills it first if it
    /// is still running.
    pub async fn restart(&mut self) {
        self.kill();
        self.spawn().await;
    }

    /// The server's process id.
    pub fn pid(&self) -> u32 {
        self.child.as_ref().expect("the server is running").id()
    }

    /// The server's stderr (its logs) so far.
    pub fn logs(&self) -> String {
        std::fs::read_to_string(self.log_path()).unwrap_or_default()
    }

    fn log_path(&self) -> PathBuf {
        self.db.dir().join("server.log")
    }

    async fn spawn(&mut self) {
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(self.log_path())
            .expect("open the server log");
        let extra: Vec<&str> = self.args.iter().map(String::as_str).collect();
        let mut child = Command::new(csdlab_bin())
            .args(serve_args(&self.db, &extra))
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
        let (rest_tx, rest) = tokio::sync::mpsc::unbounded_channel();
        // The reader keeps draining stdout after the first line so the server never blocks
        // on it, and hands on every later line.
        std::thread::spawn(move || {
            let mut lines = BufReader::new(stdout).lines();
            if let Some(Ok(line)) = lines.next() {
                let _ = tx.send(line);
            }
            for line in lines.map_while(Result::ok) {
                let _ = rest_tx.send(line);
            }
        });
        *self.stdout.get_mut() = rest;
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
        self.api = self.api.at(base_url);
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
