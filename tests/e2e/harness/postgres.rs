//! Throwaway PostgreSQL clusters: `initdb` into a temp dir and `pg_ctl start` on a free
//! port of 127.0.0.1 (its socket in the same dir), run as an unprivileged user — the
//! `postgres` system user if this process is root, else this process's user. No
//! container: the binaries are Debian's `postgresql` package's.
//!
//! The PostgreSQL run's tests share one cluster ([`shared`]), started by the first test
//! that needs it, each test in a fresh database of its own. A test that restarts or
//! stops PostgreSQL starts a cluster of its own ([`PgCluster::start`]).
//!
//! No cluster outlives the test process: each has a watchdog, a shell that waits for
//! the end of its stdin — a pipe only this process holds, closed when the cluster is
//! dropped or this process ends however it ends (`kill -9` included) — and then stops
//! the cluster and deletes its dir.

use std::ffi::OsStr;
use std::io::Write;
use std::net::TcpListener;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Output, Stdio};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering};

/// The role the clusters are made with (trusted: no password).
const ROLE: &str = "csdlab";
/// Tries at a free port before giving up: another process may take the port between
/// the probe and the start.
const START_TRIES: usize = 5;

/// Settings for tests, beside `port`. Each server holds a pool of up to 16 connections
/// (`--db-pool`), opened as needed, and the tests run in parallel, some with several
/// servers at once: 500 leaves room. `fsync` stays on: durability is part of what the
/// suite tests.
const SETTINGS: &str = "
listen_addresses = '127.0.0.1'
max_connections = 500
";

/// The cluster the PostgreSQL run's tests share, started on first use.
pub fn shared() -> &'static PgCluster {
    static SHARED: OnceLock<PgCluster> = OnceLock::new();
    SHARED.get_or_init(PgCluster::start)
}

/// One throwaway cluster; dropping it stops it and deletes its files.
pub struct PgCluster {
    server: PgServer,
    /// The data directory.
    data: PathBuf,
    /// The watchdog's stdin: closing it sets the watchdog going.
    watchdog_stdin: Option<ChildStdin>,
    watchdog: Child,
}

/// How to reach a cluster and run its client tools: what a database made in it keeps.
#[derive(Clone, Debug)]
pub struct PgServer {
    bin: PathBuf,
    port: u16,
}

impl PgCluster {
    /// `initdb` and `pg_ctl start` on a free port; panics (with PostgreSQL's own words)
    /// if it cannot.
    pub fn start() -> PgCluster {
        let bin = bin_dir().to_path_buf();
        let dir = tempfile::Builder::new()
            .prefix("csdlab-pg-")
            .tempdir()
            .expect("create the cluster's temp dir")
            .keep();
        if let Some(user) = unprivileged_user() {
            std::os::unix::fs::chown(&dir, Some(user.uid), Some(user.gid))
                .expect("give the cluster's dir to the postgres user");
        }
        let (watchdog, watchdog_stdin) = spawn_watchdog(&bin, &dir);
        let data = dir.join("data");
        let initdb = as_cluster_user(Command::new(bin.join("initdb")), &dir)
            .args(["--auth", "trust", "--username", ROLE])
            .args(["--encoding", "UTF8", "--locale", "C.UTF-8"])
            // The cluster is thrown away: initdb need not wait for its files to reach
            // the disk (the server's own writes are fsynced as usual).
            .args(["--no-sync", "--no-instructions", "--pgdata"])
            .arg(&data)
            .output()
            .expect("run initdb");
        expect_success("initdb", &initdb);
        let mut settings = std::fs::OpenOptions::new()
            .append(true)
            .open(data.join("postgresql.conf"))
            .expect("open postgresql.conf");
        writeln!(
            settings,
            "{SETTINGS}unix_socket_directories = '{}'",
            dir.display()
        )
        .expect("write postgresql.conf");
        let mut cluster = PgCluster {
            server: PgServer { bin, port: 0 },
            data,
            watchdog_stdin: Some(watchdog_stdin),
            watchdog,
        };
        let mut failures = Vec::new();
        for _ in 0..START_TRIES {
            cluster.server.port = free_port();
            match cluster.pg_ctl_start() {
                Ok(()) => return cluster,
                Err(failure) => failures.push(failure),
            }
        }
        panic!(
            "PostgreSQL did not start in {START_TRIES} tries:\n{}",
            failures.join("\n")
        );
    }

    /// The URL of the database `db` in this cluster.
    pub fn url(&self, db: &str) -> String {
        self.server.url(db)
    }

    /// The temp dir that holds its files.
    pub fn dir(&self) -> &Path {
        self.data.parent().expect("the data dir is in the temp dir")
    }

    /// How to reach this cluster.
    pub fn server(&self) -> &PgServer {
        &self.server
    }

    /// A fresh, empty database; returns its name.
    pub fn create_database(&self) -> String {
        self.server.create_database(None)
    }

    /// `pg_ctl stop -m fast`: the clients are disconnected, the files stay.
    pub fn stop(&self) {
        let output = self.pg_ctl(&["stop", "--mode", "fast", "--wait"]);
        expect_success("pg_ctl stop", &output);
    }

    /// `pg_ctl start` again on the same port and files, after [`PgCluster::stop`].
    pub fn start_again(&self) {
        if let Err(failure) = self.pg_ctl_start() {
            panic!("PostgreSQL did not start again: {failure}");
        }
    }

    fn pg_ctl_start(&self) -> Result<(), String> {
        let log = self.data.with_file_name("postgresql.log");
        let port = format!("-p {}", self.server.port);
        let output = self.pg_ctl(&[
            "start".as_ref(),
            "--wait".as_ref(),
            "--timeout=60".as_ref(),
            "-o".as_ref(),
            port.as_ref(),
            "--log".as_ref(),
            log.as_os_str(),
        ]);
        if output.status.success() {
            return Ok(());
        }
        Err(format!(
            "pg_ctl start on port {}: {}{}\nits log:\n{}",
            self.server.port,
            String::from_utf8_lossy(&output.stdout),
            String::from_utf8_lossy(&output.stderr),
            std::fs::read_to_string(&log).unwrap_or_default()
        ))
    }

    fn pg_ctl(&self, args: &[impl AsRef<OsStr>]) -> Output {
        as_cluster_user(Command::new(self.server.bin.join("pg_ctl")), self.dir())
            .arg("--pgdata")
            .arg(&self.data)
            .args(args)
            .stdin(Stdio::null())
            .output()
            .expect("run pg_ctl")
    }
}

impl Drop for PgCluster {
    fn drop(&mut self) {
        drop(self.watchdog_stdin.take());
        let _ = self.watchdog.wait();
    }
}

impl PgServer {
    /// The URL of the database `db`.
    pub fn url(&self, db: &str) -> String {
        format!("postgres://{ROLE}@127.0.0.1:{}/{db}", self.port)
    }

    /// A fresh database, empty or (`template`) a copy of another one no client is
    /// connected to; returns its name.
    pub fn create_database(&self, template: Option<&str>) -> String {
        static NEXT: AtomicU64 = AtomicU64::new(0);
        let name = format!("e2e_{}", NEXT.fetch_add(1, Ordering::Relaxed));
        let sql = match template {
            None => format!("CREATE DATABASE {name}"),
            Some(template) => format!("CREATE DATABASE {name} TEMPLATE {template}"),
        };
        self.psql(&sql);
        name
    }

    /// Drops the database `db`, disconnecting its clients; a cluster that is down (a test
    /// stopped it, or failed meanwhile) keeps it until the cluster is thrown away.
    pub fn drop_database(&self, db: &str) {
        let sql = format!("DROP DATABASE IF EXISTS {db} WITH (FORCE)");
        let output = self
            .client("psql")
            .args(["--no-psqlrc", "--quiet", "--set", "ON_ERROR_STOP=1"])
            .args(["--dbname", &self.url("postgres"), "--command", &sql])
            .output();
        if !output.as_ref().is_ok_and(|output| output.status.success()) {
            eprintln!("the test database {db} stays until its cluster is thrown away");
        }
    }

    /// `pg_dump --data-only` of the database `db`: every row it holds, as text.
    pub fn dump(&self, db: &str) -> Vec<u8> {
        let output = self
            .client("pg_dump")
            .args(["--data-only", "--dbname", &self.url(db)])
            .output()
            .expect("run pg_dump");
        expect_success("pg_dump", &output);
        output.stdout
    }

    /// `psql -c {sql}` on the maintenance database, which must succeed.
    fn psql(&self, sql: &str) {
        let output = self
            .client("psql")
            .args(["--no-psqlrc", "--quiet", "--set", "ON_ERROR_STOP=1"])
            .args(["--dbname", &self.url("postgres"), "--command", sql])
            .output()
            .expect("run psql");
        expect_success(&format!("psql -c {sql:?}"), &output);
    }

    /// A client tool of the cluster's version (as this process's user: a client needs
    /// no privilege).
    fn client(&self, tool: &str) -> Command {
        let mut command = Command::new(self.bin.join(tool));
        command.stdin(Stdio::null());
        command
    }
}

/// The watchdog of the cluster in `dir`: `sh`, deaf to the terminal's signals, waits
/// for the end of its stdin, then stops the cluster at once and deletes `dir`.
fn spawn_watchdog(bin: &Path, dir: &Path) -> (Child, ChildStdin) {
    const SCRIPT: &str = r#"trap '' INT TERM HUP
cat >/dev/null
"$1/pg_ctl" --pgdata "$2/data" stop --mode immediate --wait >/dev/null 2>&1
rm -rf "$2""#;
    let mut watchdog = as_cluster_user(Command::new("sh"), dir)
        .args(["-c", SCRIPT, "csdlab-pg-watchdog"])
        .arg(bin)
        .arg(dir)
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("start the cluster's watchdog");
    let stdin = watchdog.stdin.take().expect("piped stdin");
    (watchdog, stdin)
}

/// The user that owns and runs the clusters when this process is root (PostgreSQL
/// refuses to run as root).
#[derive(Clone, Copy)]
struct User {
    uid: libc::uid_t,
    gid: libc::gid_t,
}

/// `postgres` if this process is root, else none (the clusters run as this user).
fn unprivileged_user() -> Option<User> {
    static USER: OnceLock<Option<User>> = OnceLock::new();
    *USER.get_or_init(|| {
        // SAFETY: geteuid has no preconditions.
        if unsafe { libc::geteuid() } != 0 {
            return None;
        }
        // SAFETY: the name is a NUL-terminated string; the entry getpwnam returns is
        // read at once, before any other call could overwrite it (the OnceLock runs this
        // once).
        let entry = unsafe { libc::getpwnam(c"postgres".as_ptr()) };
        assert!(
            !entry.is_null(),
            "running as root, the tests run PostgreSQL as the `postgres` user, and there is none \
             (Debian's postgresql package makes it)"
        );
        // SAFETY: non-null, as just checked.
        let entry = unsafe { &*entry };
        Some(User {
            uid: entry.pw_uid,
            gid: entry.pw_gid,
        })
    })
}

/// `command`, run in `dir` as the clusters' user.
fn as_cluster_user(mut command: Command, dir: &Path) -> Command {
    command.current_dir(dir);
    if let Some(User { uid, gid }) = unprivileged_user() {
        // SAFETY: between fork and exec the closure only makes async-signal-safe calls
        // (setgroups, setgid, setuid) and allocates nothing.
        unsafe {
            command.pre_exec(move || {
                if libc::setgroups(0, std::ptr::null()) != 0
                    || libc::setgid(gid) != 0
                    || libc::setuid(uid) != 0
                {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
    }
    command
}

/// PostgreSQL's programs: the newest `/usr/lib/postgresql/*/bin` (Debian's layout), else
/// the directory of the `initdb` on PATH.
fn bin_dir() -> &'static Path {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| {
        let debian = std::fs::read_dir("/usr/lib/postgresql")
            .into_iter()
            .flatten()
            .flatten()
            .filter_map(|entry| {
                let version: u32 = entry.file_name().to_str()?.parse().ok()?;
                let bin = entry.path().join("bin");
                bin.join("initdb").is_file().then_some((version, bin))
            })
            .max();
        if let Some((_, bin)) = debian {
            return bin;
        }
        std::env::var_os("PATH")
            .into_iter()
            .flat_map(|path| std::env::split_paths(&path).collect::<Vec<_>>())
            .find(|dir| dir.join("initdb").is_file() && dir.join("pg_ctl").is_file())
            .expect(
                "PostgreSQL's initdb and pg_ctl are neither in /usr/lib/postgresql/*/bin nor on \
                 PATH: install PostgreSQL (Debian: apt-get install postgresql)",
            )
    })
}

/// A port of 127.0.0.1 free a moment ago.
fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|listener| listener.local_addr())
        .expect("find a free port")
        .port()
}

fn expect_success(what: &str, output: &Output) {
    assert!(
        output.status.success(),
        "{what}: {}{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
}
