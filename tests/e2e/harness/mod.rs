//! The end-to-end harness: starts the real `csdlab serve` binary on port 0 with a
//! fresh SQLite file in a temp dir, and hands out its address and an HTTP client.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::Duration;

/// How long a server may take to print its listening line.
const START_TIMEOUT: Duration = Duration::from_secs(60);
/// A hang guard for waiting on a job, not a speed requirement.
const JOB_TIMEOUT: Duration = Duration::from_secs(240);

/// One running `csdlab serve` child process and the temp dir that holds its database.
pub struct TestServer {
    pub base_url: String,
    pub port: u16,
    pub db_path: PathBuf,
    args: Vec<String>,
    child: Option<Child>,
    dir: tempfile::TempDir,
}

impl TestServer {
    /// A server on a fresh database with the default flags.
    pub async fn start() -> TestServer {
        TestServer::start_with(&[]).await
    }

    /// A server on a fresh database with extra `csdlab serve` flags (e.g. `--workers 1`).
    pub async fn start_with(args: &[&str]) -> TestServer {
        let dir = tempfile::tempdir().expect("create a temp dir");
        let db_path = dir.path().join("csdlab.db");
        let mut server = TestServer {
            base_url: String::new(),
            port: 0,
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

    pub fn client(&self) -> reqwest::Client {
        reqwest::Client::builder()
            .timeout(Duration::from_secs(120))
            .build()
            .expect("build an HTTP client")
    }

    /// The absolute URL of `path` (which starts with `/`).
    pub fn url(&self, path: &str) -> String {
        format!("{}{}", self.base_url, path)
    }

    /// POSTs a job and returns the job resource; panics unless the answer is 202.
    pub async fn submit(&self, body: &serde_json::Value) -> serde_json::Value {
        let response = self
            .client()
            .post(self.url("/api/v1/jobs"))
            .json(body)
            .send()
            .await
            .expect("POST /api/v1/jobs");
        let status = response.status();
        let text = response.text().await.expect("the answer's body");
        assert_eq!(
            status,
            reqwest::StatusCode::ACCEPTED,
            "submit answered {text}"
        );
        serde_json::from_str(&text).expect("a JSON job resource")
    }

    /// GET `path`, whatever it answers.
    pub async fn get(&self, path: &str) -> reqwest::Response {
        self.client().get(self.url(path)).send().await.expect("GET")
    }

    /// GET `path`, which must answer 200 with JSON.
    pub async fn get_json(&self, path: &str) -> serde_json::Value {
        let response = self.get(path).await;
        let status = response.status();
        let text = response.text().await.expect("the answer's body");
        assert_eq!(status, 200, "GET {path} answered {text}");
        serde_json::from_str(&text).expect("a JSON body")
    }

    /// GET /api/v1/jobs/{id}.
    pub async fn job(&self, id: &str) -> serde_json::Value {
        self.get_json(&format!("/api/v1/jobs/{id}")).await
    }

    /// Polls job `id` until `done` holds for it; panics after a generous hang guard.
    pub async fn wait_until(
        &self,
        id: &str,
        what: &str,
        done: impl Fn(&serde_json::Value) -> bool,
    ) -> serde_json::Value {
        let deadline = std::time::Instant::now() + JOB_TIMEOUT;
        loop {
            let job = self.job(id).await;
            if done(&job) {
                return job;
            }
            assert!(
                std::time::Instant::now() < deadline,
                "job {id} never became {what}: {job}"
            );
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }

    /// Waits until job `id` has succeeded, failed or been cancelled.
    pub async fn wait_finished(&self, id: &str) -> serde_json::Value {
        self.wait_until(id, "finished", |job| {
            matches!(
                job["status"].as_str(),
                Some("succeeded" | "failed" | "cancelled")
            )
        })
        .await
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
        let mut child = Command::new(csdlab_bin())
            .arg("serve")
            .args(["--listen", "127.0.0.1:0"])
            .arg("--db")
            .arg(&self.db_path)
            .arg("--static-dir")
            .arg(workspace_root().join("static"))
            .args(&self.args)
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
        self.port = base_url
            .rsplit(':')
            .next()
            .and_then(|p| p.parse().ok())
            .unwrap_or_else(|| panic!("no port in {base_url:?}"));
        self.base_url = base_url;
        self.child = Some(child);
    }
}

impl Drop for TestServer {
    fn drop(&mut self) {
        self.kill();
        if std::thread::panicking() {
            eprintln!(
                "--- csdlab serve log ({}) ---\n{}",
                self.base_url,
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
