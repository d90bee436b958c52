//! The reliability suite of issue 12, against the real binary on a real database (a SQLite
//! file; PostgreSQL in the `e2e_postgres` run):
//!
//! - `kill -9` at random moments (a seeded RNG; the seed is printed) with jobs running,
//!   archive PUTs and an import in flight, then a restart on the same file: no accepted
//!   job lost, none with two results, no half-written version or import, integrity ok;
//! - a flood of submissions from many connections: only 202 and 429, never a 5xx or a
//!   dropped connection, and every 202'd job listed afterwards;
//! - generated scenario bodies (mutations of the presets, [`mutations`]) POSTed as jobs
//!   and PUT as archive versions: never a 5xx, every 4xx problem+json.
//!
//! The long runs are `#[ignore]`d (`cargo test --release -p server --test e2e
//! reliability -- --ignored --nocapture`); their figures are in RELIABILITY.md. Set
//! `CSDLAB_RELIABILITY_SEED` to replay a seed.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde_json::{Value, json};

use crate::fixtures::id_of;
use crate::harness::{Api, TestServer};

#[path = "../../server/src/input/mutations.rs"]
mod mutations;

/// Simulated seconds of each job of the kill test, and the samples of its trace at the
/// default output interval of 1 ms, both ends included.
const JOB_S: i64 = 10;
const JOB_SAMPLES: i64 = JOB_S * 1000 + 1;
/// Versions in each import file of the kill test: enough that an import takes a while.
const IMPORT_VERSIONS: usize = 1000;
/// The name of the scenario the kill test PUTs new versions of.
const TARGET: &str = "kill target";
/// A hang guard for the queue to drain at the end of the kill test.
const DRAIN_TIMEOUT: Duration = Duration::from_secs(900);

/// The seed: `CSDLAB_RELIABILITY_SEED`, or the clock's nanoseconds; printed either way.
fn seed(test: &str) -> u64 {
    let seed = std::env::var("CSDLAB_RELIABILITY_SEED")
        .ok()
        .map(|s| s.parse().expect("CSDLAB_RELIABILITY_SEED is a u64"))
        .unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .expect("after 1970")
                .as_nanos() as u64
        });
    eprintln!("{test}: seed {seed} (replay with CSDLAB_RELIABILITY_SEED={seed})");
    seed
}

/// SQLite's `PRAGMA integrity_check` answer, one line per problem (`ok` if none). On
/// PostgreSQL `ok`: a client killed mid-write cannot damage the server's files.
async fn integrity(server: &TestServer) -> String {
    let mut db = server.db.connect().await;
    let lines: Vec<(String,)> = db
        .fetch_all(db.pick("PRAGMA integrity_check", "SELECT 'ok'"), &[])
        .await
        .expect("check the integrity");
    lines
        .into_iter()
        .map(|(line,)| line)
        .collect::<Vec<_>>()
        .join("; ")
}

/// An export file of `versions` versions named `name`, as a server writes one.
fn import_file(name: &str, versions: usize) -> Value {
    let versions: Vec<Value> = (1..=versions)
        .map(|v| {
            json!({
                "version": v,
                "created_at": format!("2025-02-{:02}T08:00:{:02}.000Z", 1 + v % 28, v % 60),
                "author": "importer",
                "name": name,
                "description": format!("imported step {v}"),
                "tags": ["imported"],
                "scenario": {
                    "duration_s": 2,
                    "hydraulics": { "leakage_coefficient": 1e-12 * (1.0 + v as f64 / 1000.0) },
                },
            })
        })
        .collect();
    json!({
        "format": "csdlab-scenario-export",
        "format_version": 1,
        "scenario": {
            "name": name,
            "description": "",
            "tags": ["imported"],
            "author": "importer",
            "created_at": "2025-02-01T08:00:00.000Z",
        },
        "versions": versions,
    })
}

/// Whether the resolved scenario document `document` reads as a scenario that passes
/// sim-core's validation: a version stored whole.
fn validates(document: &Value) -> bool {
    serde_json::from_value::<sim_core::Scenario>(document.clone())
        .ok()
        .is_some_and(|s| s.validate().is_ok())
}

/// What each kind of operation was doing when the server was killed.
#[derive(Default, Debug, Clone, Copy)]
struct InFlight {
    submit: bool,
    put: bool,
    import: bool,
}

/// What the clients of the kill test were told, over every cycle.
#[derive(Default)]
struct Ledger {
    /// Jobs that got a 202, and those whose submission got no answer (the kill cut it).
    accepted: BTreeSet<String>,
    unanswered_submits: u64,
    /// Submissions answered 429 (the queue cap).
    refused_submits: u64,
    /// Archive versions acknowledged (201), each with the leakage coefficient sent; the
    /// leakage coefficients of PUTs that got no answer.
    acked_versions: BTreeMap<i64, f64>,
    unanswered_puts: u64,
    /// Import names sent, each with whether a 201 came back.
    imports: Vec<(String, bool)>,
    /// Kills that cut a submission, a PUT, an import; kills with none of them in flight.
    kills_during: [u64; 3],
    kills_idle: u64,
    /// Every broken invariant, with the cycle.
    violations: Vec<String>,
}

/// The leakage coefficient of the kill test's `n`th PUT: distinct for every PUT.
fn leakage(n: u64) -> f64 {
    1e-12 * (1.0 + n as f64 / 100_000.0)
}

/// One kill cycle's load: a submitter, a PUT writer and (after `import_after`) one
/// import, each stopping at its first failed exchange (the kill).
async fn load(
    api: Api,
    target: String,
    cycle: usize,
    import_after: Duration,
    ledger: Arc<Mutex<Ledger>>,
    in_flight: Arc<[AtomicBool; 3]>,
    puts: Arc<AtomicU64>,
) {
    let submitter = {
        let (api, ledger, in_flight) = (api.clone(), ledger.clone(), in_flight.clone());
        async move {
            for n in 0.. {
                let body = json!({
                    "scenario": { "duration_s": JOB_S },
                    "label": format!("cycle {cycle} job {n}"),
                });
                in_flight[0].store(true, Ordering::SeqCst);
                let answer = api
                    .try_send(reqwest::Method::POST, "/api/v1/jobs", |r| r.json(&body))
                    .await;
                in_flight[0].store(false, Ordering::SeqCst);
                let killed = 'answer: {
                    let mut ledger = ledger.lock().unwrap();
                    match answer {
                        Ok(a) if a.status() == 202 => {
                            ledger.accepted.insert(id_of(&a.expect(202)));
                        }
                        Ok(a) if a.status() == 429 => ledger.refused_submits += 1,
                        Ok(a) => ledger.violations.push(format!(
                            "cycle {cycle}: a submission answered {}: {}",
                            a.status(),
                            a.text()
                        )),
                        Err(_) => {
                            ledger.unanswered_submits += 1;
                            break 'answer true;
                        }
                    }
                    false
                };
                if killed {
                    return;
                }
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        }
    };
    let writer = {
        let (api, ledger, in_flight) = (api.clone(), ledger.clone(), in_flight.clone());
        async move {
            loop {
                let leak = leakage(puts.fetch_add(1, Ordering::SeqCst));
                let body = json!({
                    "name": TARGET,
                    "scenario": { "duration_s": 2, "hydraulics": { "leakage_coefficient": leak } },
                });
                let path = format!("/api/v1/scenarios/{target}");
                in_flight[1].store(true, Ordering::SeqCst);
                let answer = api
                    .try_send(reqwest::Method::PUT, &path, |r| r.json(&body))
                    .await;
                in_flight[1].store(false, Ordering::SeqCst);
                let killed = 'answer: {
                    let mut ledger = ledger.lock().unwrap();
                    match answer {
                        Ok(a) if a.status() == 201 => {
                            let version = a.expect(201)["version"].as_i64().expect("a version");
                            if let Some(before) = ledger.acked_versions.insert(version, leak) {
                                ledger.violations.push(format!(
                                    "cycle {cycle}: version {version} acknowledged twice \
                                 ({before} and {leak})"
                                ));
                            }
                        }
                        Ok(a) => ledger.violations.push(format!(
                            "cycle {cycle}: a PUT answered {}: {}",
                            a.status(),
                            a.text()
                        )),
                        Err(_) => {
                            ledger.unanswered_puts += 1;
                            break 'answer true;
                        }
                    }
                    false
                };
                if killed {
                    return;
                }
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        }
    };
    let importer = async move {
        tokio::time::sleep(import_after).await;
        let name = format!("import {cycle}");
        let file = import_file(&name, IMPORT_VERSIONS);
        in_flight[2].store(true, Ordering::SeqCst);
        let answer = api
            .try_send(reqwest::Method::POST, "/api/v1/scenarios/import", |r| {
                r.json(&file)
            })
            .await;
        in_flight[2].store(false, Ordering::SeqCst);
        let mut ledger = ledger.lock().unwrap();
        match answer {
            Ok(a) if a.status() == 201 => ledger.imports.push((name, true)),
            Ok(a) => ledger.violations.push(format!(
                "cycle {cycle}: an import answered {}: {}",
                a.status(),
                a.text()
            )),
            Err(_) => ledger.imports.push((name, false)),
        }
    };
    tokio::join!(submitter, writer, importer);
}

/// The invariants that hold after every restart: integrity, every accepted job there,
/// every archived version whole (and every acknowledged one there with what was sent),
/// every import all or nothing. `checked` is the newest version already read back.
async fn check_restart(server: &TestServer, cycle: usize, ledger: &mut Ledger, checked: &mut i64) {
    let integrity = integrity(server).await;
    if integrity != "ok" {
        ledger
            .violations
            .push(format!("cycle {cycle}: integrity_check: {integrity}"));
    }

    let listed: HashMap<String, Value> = server
        .jobs()
        .list_all("", 500)
        .await
        .into_iter()
        .map(|job| (id_of(&job), job))
        .collect();
    for id in &ledger.accepted {
        if !listed.contains_key(id) {
            ledger
                .violations
                .push(format!("cycle {cycle}: accepted job {id} is gone"));
        }
    }

    let scenarios = server.archive().list_all("", 100).await;
    let target = scenarios
        .iter()
        .find(|s| s["name"] == TARGET)
        .expect("the PUT target is archived");
    let latest = target["latest_version"].as_i64().expect("a latest version");
    for version in (*checked + 1)..=latest {
        let answer = server.archive().version(&id_of(target), version).await;
        if answer.status() != 200 {
            ledger.violations.push(format!(
                "cycle {cycle}: version {version} of {latest} answers {}",
                answer.status()
            ));
            continue;
        }
        let read = answer.expect(200);
        let whole = validates(&read["scenario"]);
        let sent = ledger.acked_versions.get(&version).copied();
        let kept = read["scenario"]["hydraulics"]["leakage_coefficient"].as_f64();
        if !whole || sent.is_some_and(|sent| Some(sent) != kept) {
            ledger.violations.push(format!(
                "cycle {cycle}: version {version} reads back as {} (sent {sent:?})",
                read["scenario"]
            ));
        }
    }
    *checked = latest;
    if let Some((&acked, _)) = ledger.acked_versions.last_key_value()
        && acked > latest
    {
        ledger.violations.push(format!(
            "cycle {cycle}: version {acked} was acknowledged; the newest is {latest}"
        ));
    }

    for (name, acked) in &ledger.imports {
        match scenarios.iter().find(|s| s["name"] == name.as_str()) {
            Some(imported) => {
                let versions = imported["latest_version"].as_i64();
                let listed = server
                    .archive()
                    .versions(&id_of(imported))
                    .await
                    .expect(200);
                let count = listed["items"].as_array().map(Vec::len);
                if versions != Some(IMPORT_VERSIONS as i64) || count != Some(IMPORT_VERSIONS) {
                    ledger.violations.push(format!(
                        "cycle {cycle}: import {name:?} holds {count:?} versions, latest \
                         {versions:?}, of {IMPORT_VERSIONS}"
                    ));
                }
            }
            None if *acked => ledger.violations.push(format!(
                "cycle {cycle}: acknowledged import {name:?} is gone"
            )),
            None => {}
        }
    }
}

/// The end of the kill test: once the queue has drained, every accepted job finished,
/// and every succeeded one has exactly one trace (blocks 0..n once each, every sample
/// once) and one set of metrics; no other job has a trace.
/// Returns the accepted jobs by final status, and the runs the kills interrupted (runs
/// beyond one per job).
async fn check_end(server: &TestServer, ledger: &mut Ledger) -> (BTreeMap<String, usize>, i64) {
    let deadline = Instant::now() + DRAIN_TIMEOUT;
    let jobs = loop {
        let jobs = server.jobs().list_all("", 500).await;
        let pending = jobs
            .iter()
            .filter(|j| matches!(j["status"].as_str(), Some("queued" | "running")))
            .count();
        if pending == 0 {
            break jobs;
        }
        assert!(Instant::now() < deadline, "{pending} jobs never finished");
        tokio::time::sleep(Duration::from_millis(250)).await;
    };
    let mut statuses = BTreeMap::new();
    let by_id: HashMap<String, &Value> = jobs.iter().map(|j| (id_of(j), j)).collect();
    for id in &ledger.accepted {
        match by_id.get(id) {
            Some(job) => {
                let status = job["status"].as_str().unwrap_or("?").to_string();
                if !matches!(status.as_str(), "succeeded" | "failed" | "cancelled") {
                    ledger
                        .violations
                        .push(format!("end: job {id} ended {status}"));
                }
                *statuses.entry(status).or_insert(0) += 1;
            }
            None => ledger
                .violations
                .push(format!("end: accepted job {id} is gone")),
        }
    }

    let mut db = server.db.connect().await;
    let rows: Vec<(String, i64, i64, i64, i64, i64)> = db
        .fetch_all(
            "SELECT job_id, count(*), count(DISTINCT block), min(block), max(block), \
             CAST(sum(samples) AS BIGINT) FROM trace_blocks GROUP BY job_id",
            &[],
        )
        .await
        .expect("count the trace blocks");
    let succeeded: Vec<(String,)> = db
        .fetch_all(
            "SELECT id FROM jobs WHERE status = 'succeeded' AND metrics IS NOT NULL",
            &[],
        )
        .await
        .expect("the succeeded jobs");
    let succeeded: BTreeSet<String> = succeeded.into_iter().map(|(id,)| id).collect();
    let traced: BTreeSet<String> = rows.iter().map(|(id, ..)| id.clone()).collect();
    for id in succeeded.symmetric_difference(&traced) {
        ledger.violations.push(format!(
            "end: job {id} is {} a trace",
            if succeeded.contains(id) {
                "succeeded without"
            } else {
                "not succeeded but has"
            }
        ));
    }
    for (id, blocks, distinct, first, last, samples) in &rows {
        if blocks != distinct || (*first, *last) != (0, blocks - 1) || *samples != JOB_SAMPLES {
            ledger.violations.push(format!(
                "end: job {id} has {blocks} blocks ({distinct} distinct, {first}..={last}) \
                 of {samples} samples; one trace is blocks 0.. of {JOB_SAMPLES}"
            ));
        }
    }
    let (reruns,): (i64,) = db
        .fetch_one(
            "SELECT CAST(coalesce(sum(attempts - 1), 0) AS BIGINT) FROM jobs",
            &[],
        )
        .await
        .expect("the attempts");
    let failed: Vec<(String, Option<String>)> = db
        .fetch_all("SELECT id, error FROM jobs WHERE status = 'failed'", &[])
        .await
        .expect("the failed jobs");
    for (id, error) in failed {
        // Only the poison-job rule may fail a job of this test: its runs were killed.
        if !error.as_deref().unwrap_or("").contains("server stopped") {
            ledger
                .violations
                .push(format!("end: job {id} failed: {error:?}"));
        }
    }

    // The whole history of the PUT target, in one export: versions 1..n, each whole.
    let scenarios = server.archive().list_all("", 100).await;
    let target = scenarios.iter().find(|s| s["name"] == TARGET).unwrap();
    let export = server.archive().export(&id_of(target)).await.expect(200);
    let versions = export["versions"]
        .as_array()
        .expect("an export has versions");
    for (n, version) in versions.iter().enumerate() {
        if version["version"] != n as i64 + 1 || !validates(&version["scenario"]) {
            ledger
                .violations
                .push(format!("end: exported version {n}: {version}"));
        }
    }
    (statuses, reruns)
}

/// `cycles` kill cycles on one database file; returns the ledger after the final checks.
async fn kill_cycles(test: &str, cycles: usize) {
    let seed = seed(test);
    let mut rng = StdRng::seed_from_u64(seed);
    let started = Instant::now();
    // Workers 2 as on this machine; a rate limit no test client reaches.
    let args = ["--workers", "2", "--rate-limit-per-s", "100000"];
    let mut server = TestServer::start(&args).await;
    let target = id_of(
        &server
            .archive()
            .create(&json!({ "name": TARGET, "scenario": { "duration_s": 2 } }))
            .await
            .expect(201),
    );
    let ledger = Arc::new(Mutex::new(Ledger::default()));
    let puts = Arc::new(AtomicU64::new(0));
    let mut checked = 1;
    for cycle in 0..cycles {
        let kill_after = Duration::from_millis(rng.random_range(50..1500));
        // The import starts shortly before the kill, so that the kill often cuts it.
        let import_after =
            kill_after.saturating_sub(Duration::from_millis(rng.random_range(0..600)));
        let in_flight = Arc::new([const { AtomicBool::new(false) }; 3]);
        let load = tokio::spawn(load(
            (*server).clone(),
            target.clone(),
            cycle,
            import_after,
            ledger.clone(),
            in_flight.clone(),
            puts.clone(),
        ));
        tokio::time::sleep(kill_after).await;
        let during = InFlight {
            submit: in_flight[0].load(Ordering::SeqCst),
            put: in_flight[1].load(Ordering::SeqCst),
            import: in_flight[2].load(Ordering::SeqCst),
        };
        server.kill();
        load.await.expect("the load task");
        server.restart().await;
        // The load has ended: the ledger is this task's until the next cycle.
        let mut book = std::mem::take(&mut *ledger.lock().unwrap());
        for (n, cut) in [during.submit, during.put, during.import]
            .into_iter()
            .enumerate()
        {
            book.kills_during[n] += u64::from(cut);
        }
        book.kills_idle += u64::from(!(during.submit || during.put || during.import));
        check_restart(&server, cycle, &mut book, &mut checked).await;
        *ledger.lock().unwrap() = book;
    }
    let mut book = std::mem::take(&mut *ledger.lock().unwrap());
    let (statuses, reruns) = check_end(&server, &mut book).await;
    let integrity = integrity(&server).await;
    let imported = book.imports.iter().filter(|(_, acked)| *acked).count();
    eprintln!(
        "{test}: {cycles} cycles, seed {seed}, {:.0} s: {} jobs accepted ({} submissions \
         got no answer: cut, or sent after the kill; {} refused 429) ended {statuses:?}, \
         {reruns} runs interrupted and run again; {} PUTs acknowledged ({} got no answer, {} \
         versions in all); {} imports sent, {imported} acknowledged; kills during a submission {}, \
         a PUT {}, an import {}, none of them {}; integrity {integrity}; {} violations",
        started.elapsed().as_secs_f64(),
        book.accepted.len(),
        book.unanswered_submits,
        book.refused_submits,
        book.acked_versions.len(),
        book.unanswered_puts,
        checked,
        book.imports.len(),
        book.kills_during[0],
        book.kills_during[1],
        book.kills_during[2],
        book.kills_idle,
        book.violations.len(),
    );
    assert!(
        book.violations.is_empty(),
        "seed {seed}: {:#?}",
        book.violations
    );
    assert_eq!(integrity, "ok");
    // The test did what it says: jobs ran, versions and imports were written and cut.
    assert!(
        statuses.get("succeeded").copied().unwrap_or(0) > 0,
        "{statuses:?}"
    );
    assert!(!book.acked_versions.is_empty() && !book.imports.is_empty());
}

#[tokio::test]
async fn kill_9_at_random_moments_loses_nothing_and_halves_nothing() {
    kill_cycles("kill -9, CI", 4).await;
}

#[tokio::test]
#[ignore = "the soak: 100 cycles, a few minutes; figures in RELIABILITY.md"]
async fn kill_9_soak_100_cycles() {
    kill_cycles("kill -9 soak", 100).await;
}

/// What a flood of submissions got back.
#[derive(Default, Debug)]
struct Flood {
    accepted: Vec<String>,
    /// 429s by problem type (`/problems/queue-full`, `/problems/too-many-requests`).
    refused: BTreeMap<String, u64>,
    /// Any other status, with a body.
    other: BTreeMap<u16, (u64, String)>,
    /// 429s without `Retry-After` (whole seconds) or not problem+json.
    bad_refusals: Vec<String>,
    connection_errors: Vec<String>,
}

/// `submissions` submissions, 64 at a time, each on a pooled connection, against a
/// `queue_cap` and a rate limit of `rate` a second (bursts of 4 s worth) that make both
/// 202 and both kinds of 429 happen.
async fn flood(test: &str, submissions: usize, queue_cap: u32, rate: u32) {
    use futures_util::StreamExt;
    let (queue_cap, rate) = (queue_cap.to_string(), rate.to_string());
    let server = TestServer::start(&[
        "--workers",
        "1",
        "--queue-cap",
        &queue_cap,
        "--rate-limit-per-s",
        &rate,
    ])
    .await;
    let api: Api = (*server).clone();
    let started = Instant::now();
    let answers: Vec<_> = futures_util::stream::iter(0..submissions)
        .map(|n| {
            let api = api.clone();
            async move {
                let body = json!({
                    "scenario": { "duration_s": 0.5, "solver": { "output_interval_s": 0.01 } },
                    "label": format!("flood {n}"),
                });
                api.try_send(reqwest::Method::POST, "/api/v1/jobs", |r| r.json(&body))
                    .await
            }
        })
        .buffer_unordered(64)
        .collect()
        .await;
    let elapsed = started.elapsed().as_secs_f64();
    let mut flood = Flood::default();
    for answer in answers {
        let answer = match answer {
            Ok(answer) => answer,
            Err(error) => {
                flood.connection_errors.push(error.to_string());
                continue;
            }
        };
        match answer.status() {
            202 => flood.accepted.push(id_of(&answer.expect(202))),
            429 => {
                let retry_after = answer.header_opt("retry-after").map(str::to_string);
                let content_type = answer.header_opt("content-type").map(str::to_string);
                let problem = answer.expect(429);
                let kind = problem["type"].as_str().unwrap_or("?").to_string();
                if content_type.as_deref() != Some("application/problem+json")
                    || retry_after
                        .as_deref()
                        .and_then(|s| s.parse::<u64>().ok())
                        .is_none_or(|s| s < 1)
                {
                    flood.bad_refusals.push(format!(
                        "{kind}: {content_type:?}, Retry-After {retry_after:?}"
                    ));
                }
                *flood.refused.entry(kind).or_insert(0) += 1;
            }
            status => {
                let entry = flood.other.entry(status).or_insert((0, answer.text()));
                entry.0 += 1;
            }
        }
    }
    let refused: u64 = flood.refused.values().sum();
    eprintln!(
        "{test}: {submissions} submissions, 64 at a time, queue cap {queue_cap}, {rate} requests \
         a second: {elapsed:.2} s ({:.0} a second): \
         {} 202, {refused} 429 {:?}, other {:?}, {} connection errors; load {}",
        submissions as f64 / elapsed,
        flood.accepted.len(),
        flood.refused,
        flood.other,
        flood.connection_errors.len(),
        std::fs::read_to_string("/proc/loadavg")
            .unwrap_or_default()
            .trim(),
    );
    assert!(
        flood.other.is_empty(),
        "only 202 and 429: {:?}",
        flood.other
    );
    assert!(
        flood.connection_errors.is_empty(),
        "{} connection errors, the first: {:?}",
        flood.connection_errors.len(),
        flood.connection_errors.first()
    );
    assert!(flood.bad_refusals.is_empty(), "{:?}", flood.bad_refusals);
    // The configuration makes both answers happen, and both reasons for a 429.
    assert!(!flood.accepted.is_empty(), "{flood:?}");
    assert!(
        flood.refused.contains_key("/problems/queue-full")
            && flood.refused.contains_key("/problems/too-many-requests"),
        "{:?}",
        flood.refused
    );
    assert_eq!(
        flood.accepted.len() + refused as usize,
        submissions,
        "every submission answered once"
    );

    // The server still answers, and every 202'd job is there (once the rate limit lets
    // the admin list them).
    tokio::time::sleep(Duration::from_secs(5)).await;
    let health = server.get("/healthz").await;
    assert_eq!(health.status(), 200, "/healthz: {}", health.text());
    let listed: BTreeSet<String> = server
        .jobs()
        .list_all("", 500)
        .await
        .iter()
        .map(id_of)
        .collect();
    let missing: Vec<&String> = flood
        .accepted
        .iter()
        .filter(|id| !listed.contains(*id))
        .collect();
    assert!(missing.is_empty(), "202'd jobs not listed: {missing:?}");
    assert_eq!(
        listed.len(),
        flood.accepted.len(),
        "no job that was refused"
    );
}

#[tokio::test]
async fn a_flood_of_submissions_gets_only_202_and_429() {
    flood("flood, CI", 1_000, 50, 100).await;
}

#[tokio::test]
#[ignore = "the long flood: 10,000 submissions; figures in RELIABILITY.md"]
async fn a_flood_of_10_000_submissions_gets_only_202_and_429() {
    flood("flood", 10_000, 2_000, 200).await;
}

/// Generated bodies (mutated scenario documents, and now and then the JSON text cut
/// short or the body around the scenario mangled) POSTed as jobs and PUT as archive
/// versions: never a 5xx, every 4xx problem+json, the server up at the end.
async fn fuzz_bodies(test: &str, cases: usize) {
    use proptest::strategy::{Strategy, ValueTree};
    use proptest::test_runner::{Config, TestRng, TestRunner};
    let seed = seed(test);
    let mut rng = StdRng::seed_from_u64(seed);
    let mut seed_bytes = [0u8; 32];
    rng.fill(&mut seed_bytes);
    let mut runner = TestRunner::new_with_rng(
        Config::default(),
        TestRng::from_seed(proptest::test_runner::RngAlgorithm::ChaCha, &seed_bytes),
    );
    // Accepted jobs queue up (one worker, a queue cap of 20) and then get 429.
    let server = TestServer::start(&[
        "--workers",
        "1",
        "--queue-cap",
        "20",
        "--rate-limit-per-s",
        "100000",
    ])
    .await;
    let target = id_of(
        &server
            .archive()
            .create(&json!({ "name": "fuzz target", "scenario": {} }))
            .await
            .expect(201),
    );
    let strategy = mutations::document();
    let started = Instant::now();
    let mut statuses: BTreeMap<(&str, u16), u64> = BTreeMap::new();
    let mut violations = Vec::new();
    for case in 0..cases {
        let document = strategy
            .new_tree(&mut runner)
            .expect("a generated document")
            .current();
        let (job, version) = match rng.random_range(0..10) {
            // The body around the scenario, mangled.
            0 => (
                json!({ "scenario": document, "analysis": document, "label": document }),
                json!({ "name": document, "tags": document, "scenario": document }),
            ),
            _ => (
                json!({ "scenario": document, "label": format!("fuzz {case}") }),
                json!({ "name": "fuzz target", "scenario": document }),
            ),
        };
        for (what, method, path, body) in [
            (
                "POST job",
                reqwest::Method::POST,
                "/api/v1/jobs".to_string(),
                job,
            ),
            (
                "PUT version",
                reqwest::Method::PUT,
                format!("/api/v1/scenarios/{target}"),
                version,
            ),
        ] {
            // Cut short at any byte, inside a character too.
            let mut text = body.to_string().into_bytes();
            if rng.random_range(0..10) == 0 {
                text.truncate(rng.random_range(0..text.len()));
            }
            let answer = server
                .try_send(method, &path, |r| {
                    r.header("content-type", "application/json")
                        .body(text.clone())
                })
                .await;
            let answer = match answer {
                Ok(answer) => answer,
                Err(error) => {
                    violations.push(format!("case {case}: {what}: {error}"));
                    continue;
                }
            };
            let status = answer.status();
            *statuses.entry((what, status)).or_insert(0) += 1;
            let problem_json =
                answer.header_opt("content-type") == Some("application/problem+json");
            if status >= 500 || (status >= 400 && !problem_json) {
                violations.push(format!(
                    "case {case}: {what} answered {status}: {} to {}",
                    answer.text(),
                    String::from_utf8_lossy(&text[..text.len().min(2000)])
                ));
            }
        }
    }
    eprintln!(
        "{test}: {cases} generated cases (twice: a job, a version) in {:.1} s: {statuses:?}; \
         {} violations",
        started.elapsed().as_secs_f64(),
        violations.len()
    );
    assert!(violations.is_empty(), "seed {seed}: {violations:#?}");
    let health = server.get("/healthz").await;
    assert_eq!(health.status(), 200, "/healthz: {}", health.text());
    // Both ends are reached: bodies accepted and bodies refused.
    let accepted = statuses.get(&("PUT version", 201)).copied().unwrap_or(0)
        + statuses.get(&("POST job", 202)).copied().unwrap_or(0);
    assert!(accepted > 0, "{statuses:?}");
    assert!(statuses.contains_key(&("POST job", 422)), "{statuses:?}");
}

#[tokio::test]
async fn generated_bodies_never_get_a_5xx() {
    fuzz_bodies("fuzz, CI", 600).await;
}

#[tokio::test]
#[ignore = "the long run: 100,000 generated bodies; figures in RELIABILITY.md"]
async fn generated_bodies_soak() {
    fuzz_bodies("fuzz soak", 100_000).await;
}
