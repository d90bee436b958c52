//! Many nodes on one PostgreSQL database (issue 16): jobs and study members survive a
//! node's `kill -9` and run exactly once, SSE and cancel reach across nodes, a restart of
//! PostgreSQL loses and doubles nothing, and two worker nodes work side by side.

use std::cell::Cell;
use std::collections::{HashMap, HashSet};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime};

use serde_json::{Value, json};

use crate::harness::{Api, PgCluster, TestDb, TestServer};

/// The lease a run holds without a heartbeat (`jobs/worker.rs`' `LEASE_MS`).
const LEASE: Duration = Duration::from_secs(10);
/// How long after a lease ran out a worker takes the run back at the latest: the rescue
/// looks every second, a claim after it.
const RESCUE_SLACK: Duration = Duration::from_secs(3);
/// A hang guard for waits that normally end in seconds.
const HANG_GUARD: Duration = Duration::from_secs(180);

/// Unix seconds of the server's `YYYY-MM-DDTHH:MM:SS.sssZ`.
fn unix_s(text: &str) -> f64 {
    let (date, time) = text.trim_end_matches('Z').split_once('T').unwrap();
    let ymd: Vec<i64> = date.split('-').map(|p| p.parse().unwrap()).collect();
    let hms: Vec<f64> = time.split(':').map(|p| p.parse().unwrap()).collect();
    // Days from the civil date (Howard Hinnant's algorithm).
    let (y, m, d) = (ymd[0] - i64::from(ymd[1] <= 2), ymd[1], ymd[2]);
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let doy = (153 * (m + if m > 2 { -3 } else { 9 }) + 2) / 5 + d - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    let days = era * 146_097 + doe - 719_468;
    days as f64 * 86_400.0 + hms[0] * 3600.0 + hms[1] * 60.0 + hms[2]
}

fn now_s() -> f64 {
    SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
}

/// What every node here runs with beside its own flags: the tests poll more often than
/// one person would.
const NODE_FLAGS: [&str; 2] = ["--rate-limit-per-s", "100000"];

/// A node on `db` with `args`.
async fn node(db: &TestDb, args: &[&str]) -> TestServer {
    let args: Vec<&str> = NODE_FLAGS
        .iter()
        .copied()
        .chain(args.iter().copied())
        .collect();
    TestServer::start_in(db.clone(), &args).await
}

/// `n` nodes on one database, each with `args`, once `GET /api/v1/nodes` lists them all
/// alive.
async fn nodes(db: &TestDb, n: usize, args: &[&str]) -> Vec<TestServer> {
    let mut nodes = Vec::with_capacity(n);
    for _ in 0..n {
        nodes.push(node(db, args).await);
    }
    alive_nodes(&nodes[0], n).await;
    nodes
}

/// The nodes `api` lists, once `n` of them are alive (a node registers just after it
/// starts listening).
async fn alive_nodes(api: &Api, n: usize) -> Vec<Value> {
    let listed = wait_for(api, "/api/v1/nodes", "the nodes register", |nodes| {
        nodes
            .as_array()
            .unwrap()
            .iter()
            .filter(|node| node["alive"] == true)
            .count()
            >= n
    })
    .await;
    listed.as_array().unwrap().clone()
}

/// Every job of the database, read through `api` page by page.
async fn all_jobs(api: &Api) -> Vec<Value> {
    api.jobs().list_all("", 100).await
}

/// Polls `done` on `api`'s answer to `path` until it holds or the hang guard ends.
async fn wait_for(api: &Api, path: &str, what: &str, done: impl Fn(&Value) -> bool) -> Value {
    let start = Instant::now();
    loop {
        let answer = api.get(path).await.expect(200);
        if done(&answer) {
            return answer;
        }
        assert!(start.elapsed() < HANG_GUARD, "{what}: still {answer}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// The jobs node `id` runs, as `GET /api/v1/nodes` on `api`'s node lists them.
async fn running_on(api: &Api, id: &str) -> Vec<String> {
    let nodes = api.get("/api/v1/nodes").await.expect(200);
    nodes
        .as_array()
        .unwrap()
        .iter()
        .find(|node| node["id"] == id)
        .map(|node| {
            node["running_jobs"]
                .as_array()
                .unwrap()
                .iter()
                .map(|job| job.as_str().unwrap().to_string())
                .collect()
        })
        .unwrap_or_default()
}

/// Whether any node runs a job, as `GET /api/v1/nodes` on `api`'s node lists them.
async fn running_on_any(api: &Api) -> bool {
    let nodes = api.get("/api/v1/nodes").await.expect(200);
    nodes
        .as_array()
        .unwrap()
        .iter()
        .any(|node| !node["running_jobs"].as_array().unwrap().is_empty())
}

/// This node's own id, as it lists itself.
async fn node_id(api: &Api) -> String {
    let nodes = api.get("/api/v1/nodes").await.expect(200);
    nodes
        .as_array()
        .unwrap()
        .iter()
        .find(|node| node["this_node"] == true)
        .expect("a node lists itself")["id"]
        .as_str()
        .unwrap()
        .to_string()
}

#[tokio::test]
async fn three_nodes_run_300_jobs_exactly_once_though_one_is_killed_mid_run() {
    let db = TestDb::fresh();
    let mut servers = nodes(&db, 3, &["--workers", "1"]).await;
    let victim = node_id(&servers[1]).await;
    // 10 simulated s: 50–100 ms of computing each, so that three workers fall behind the
    // submissions (about 10 ms each) and the queue still holds jobs when they end; with
    // jobs of 2 s the workers kept up, and nothing was left to kill the victim in.
    let mut ids = Vec::with_capacity(300);
    for n in 0..300 {
        let api = &servers[n % 3];
        ids.push(
            api.jobs()
                .submit_scenario(json!({"duration_s": 10.0}))
                .await,
        );
    }
    // Kill the victim while it holds a run, once a sixth of the jobs are done.
    wait_for(
        &servers[0],
        "/api/v1/jobs?status=succeeded&limit=50",
        "progress",
        |page| page["items"].as_array().unwrap().len() >= 50,
    )
    .await;
    let looking = Instant::now();
    let held = loop {
        let held = running_on(&servers[0], &victim).await;
        if !held.is_empty() {
            break held;
        }
        assert!(
            looking.elapsed() < HANG_GUARD,
            "the victim node never held a run to be killed in"
        );
        let queued = servers[0]
            .get("/api/v1/jobs?status=queued&limit=1")
            .await
            .expect(200);
        assert!(
            !queued["items"].as_array().unwrap().is_empty() || !running_on_any(&servers[0]).await,
            "the queue drained before the victim was caught holding a run"
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    };
    servers[1].kill();
    let killed_at = now_s();

    let api = &servers[0];
    let start = Instant::now();
    let jobs = loop {
        let jobs = all_jobs(api).await;
        if jobs.iter().all(|job| job["status"] == "succeeded") && jobs.len() == 300 {
            break jobs;
        }
        assert!(
            jobs.iter().all(|job| job["status"] != "failed"),
            "no job fails: {:?}",
            jobs.iter().find(|job| job["status"] == "failed")
        );
        assert!(start.elapsed() < HANG_GUARD, "the jobs do not all succeed");
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    let listed: HashSet<&str> = jobs.iter().map(|job| job["id"].as_str().unwrap()).collect();
    assert_eq!(
        listed,
        ids.iter().map(String::as_str).collect(),
        "every job, once each"
    );
    for id in &held {
        let job = api.jobs().get(id).await.expect(200);
        if unix_s(job["finished_at"].as_str().unwrap()) <= killed_at {
            continue; // it finished between the listing and the kill
        }
        assert!(job["attempts"].as_i64().unwrap() >= 2, "run again: {job}");
        let restarted = unix_s(job["started_at"].as_str().unwrap()) - killed_at;
        assert!(
            restarted <= (LEASE + RESCUE_SLACK).as_secs_f64(),
            "the dead node's job {id} was rescued {restarted:.1} s after the kill"
        );
    }
    // One result each: every trace is whole (as many samples as any other's).
    let lengths: HashSet<usize> = trace_lengths(api, &held, &ids[..3]).await;
    assert_eq!(
        lengths.len(),
        1,
        "every trace has the same samples: {lengths:?}"
    );
}

/// The sample counts of the traces of `a` and `b`.
async fn trace_lengths(api: &Api, a: &[String], b: &[String]) -> HashSet<usize> {
    let mut lengths = HashSet::new();
    for id in a.iter().chain(b) {
        let answer = api.jobs().trace_csv(id, "").await;
        assert_eq!(answer.status(), 200, "{}", answer.text());
        lengths.insert(answer.text().lines().count());
    }
    lengths
}

#[tokio::test]
async fn a_study_over_three_nodes_one_killed_runs_every_member_exactly_once() {
    let db = TestDb::fresh();
    let mut servers = nodes(&db, 3, &["--workers", "1"]).await;
    let definition = json!({
        "name": "spread",
        "base": {"scenario": {"duration_s": 2.0}},
        "parameters": [{"path": "controller.pid.kp", "range": [1e-6, 4e-6], "steps": 36}],
        "design": {"kind": "grid"},
        "keep_traces": "all",
    });
    let study = servers[0]
        .post_json("/api/v1/studies", &definition)
        .await
        .expect(202);
    let id = study["id"].as_str().unwrap().to_string();
    let path = format!("/api/v1/studies/{id}");
    wait_for(&servers[0], &path, "a few members", |study| {
        study["counts"]["succeeded"].as_u64().unwrap() >= 6
    })
    .await;
    servers[2].kill();
    let study = wait_for(&servers[1], &path, "the study ends", |study| {
        study["status"] != "running"
    })
    .await;
    assert_eq!(study["status"], "succeeded", "{study}");
    assert_eq!(study["counts"]["succeeded"], 36, "{study}");
    let page = servers[0]
        .get(&format!("{path}/members?limit=100"))
        .await
        .expect(200);
    let members = page["items"].as_array().unwrap();
    assert_eq!(members.len(), 36);
    let indices: HashSet<u64> = members
        .iter()
        .map(|m| m["index"].as_u64().unwrap())
        .collect();
    assert_eq!(indices.len(), 36, "every member once");
    let kept: HashSet<&str> = members
        .iter()
        .map(|m| m["job_id"].as_str().expect("each member's run is kept"))
        .collect();
    assert_eq!(kept.len(), 36, "one kept run per member");
    for job in &kept {
        let job = servers[1].jobs().get(job).await.expect(200);
        assert_eq!(job["status"], "succeeded", "{job}");
        assert_eq!(job["attempts"], 1, "a kept run is written once: {job}");
    }
}

#[tokio::test]
async fn sse_on_one_node_follows_a_run_on_another_and_a_cancel_there_stops_it_within_a_second() {
    let db = TestDb::fresh();
    let api = node(&db, &["--role", "api"]).await;
    let _worker = node(&db, &["--role", "worker", "--workers", "1"]).await;
    let worker_id = alive_nodes(&api, 2)
        .await
        .iter()
        .find(|node| node["role"] == "worker")
        .expect("the worker node is listed")["id"]
        .as_str()
        .unwrap()
        .to_string();
    // About a minute of computing: it runs until it is cancelled.
    let id = api
        .jobs()
        .submit_scenario(json!({"duration_s": 1500.0}))
        .await;
    let mut events = api.jobs().events(&id).await;
    let mut progressed = false;
    while let Some((name, data)) = tokio::time::timeout(Duration::from_secs(30), events.next())
        .await
        .unwrap()
    {
        if name == "progress" && data["progress"].as_f64().unwrap() > 0.0 {
            progressed = true;
            break;
        }
    }
    assert!(
        progressed,
        "the api node's stream shows the worker node's progress"
    );
    assert_eq!(running_on(&api, &worker_id).await, vec![id.clone()]);

    let cancelled_at = now_s();
    api.jobs().cancel(&id).await.expect(200);
    let ended = loop {
        let (name, data) = tokio::time::timeout(Duration::from_secs(10), events.next())
            .await
            .unwrap()
            .expect("the stream ends with the status");
        if name == "status" {
            break data;
        }
    };
    assert_eq!(ended["status"], "cancelled");
    // The worker node's one worker is free again: the next job starts at once.
    let next = api.jobs().submit_scenario(json!({"duration_s": 0.2})).await;
    let next = api.jobs().wait_finished(&next).await;
    assert_eq!(next["status"], "succeeded");
    let freed = unix_s(next["started_at"].as_str().unwrap()) - cancelled_at;
    assert!(
        freed < 1.0,
        "the run on the worker node stopped {freed:.2} s after the cancel"
    );
}

/// What one submitter saw over the outage.
#[derive(Default)]
struct Submitted {
    accepted: Vec<String>,
    statuses: HashMap<u16, usize>,
    retry_after_seen: bool,
}

/// PostgreSQL stops 2 s into a steady load of submissions and starts again 7 s later, on
/// a timeline of its own: a submission during the outage waits out the pool's acquire
/// timeout (5 s), which the outage outlasts, so some are refused; the load may not pace
/// the outage. Four submitters go on until 2 s after the restart; each node's `/readyz`
/// is probed meanwhile.
#[tokio::test]
async fn a_postgres_restart_under_load_loses_and_doubles_no_job_and_answers_503_meanwhile() {
    let cluster = Arc::new(PgCluster::start());
    let db = TestDb::in_cluster(&cluster);
    let servers = nodes(&db, 2, &["--workers", "1"]).await;
    let body = json!({"scenario": {"duration_s": 0.5}});
    let restarted: Cell<Option<Instant>> = Cell::new(None);
    let outage = {
        let cluster = Arc::clone(&cluster);
        tokio::task::spawn_blocking(move || {
            std::thread::sleep(Duration::from_secs(2));
            cluster.stop();
            std::thread::sleep(Duration::from_secs(7));
            cluster.start_again();
        })
    };
    let start = Instant::now();
    let submitter = |first: usize| {
        let (servers, body, restarted) = (&servers, &body, &restarted);
        async move {
            let mut seen = Submitted::default();
            let mut n = first;
            while restarted
                .get()
                .is_none_or(|at| at.elapsed() < Duration::from_secs(2))
            {
                assert!(start.elapsed() < HANG_GUARD, "the outage does not end");
                let api = &servers[n % servers.len()];
                n += 1;
                let answer = api.jobs().submit(body).await;
                *seen.statuses.entry(answer.status()).or_default() += 1;
                match answer.status() {
                    202 => seen
                        .accepted
                        .push(answer.expect(202)["id"].as_str().unwrap().to_string()),
                    503 => {
                        seen.retry_after_seen |= answer.header_opt("retry-after").is_some();
                    }
                    other => panic!(
                        "a submission during the outage got {other}: {}",
                        answer.text()
                    ),
                }
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
            seen
        }
    };
    let outage = async {
        outage.await.expect("stop and start PostgreSQL");
        restarted.set(Some(Instant::now()));
    };
    // Each node's /readyz, every 100 ms, until the restart.
    let probe = |node: usize| {
        let (server, restarted) = (&servers[node], &restarted);
        async move {
            let mut not_ready = 0;
            while restarted.get().is_none() {
                not_ready += usize::from(server.get("/readyz").await.status() == 503);
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
            not_ready
        }
    };
    let ((), seen, not_ready) = tokio::join!(
        outage,
        futures_util::future::join_all((0..4).map(submitter)),
        futures_util::future::join_all((0..servers.len()).map(probe))
    );
    let mut accepted = Vec::new();
    let mut statuses: HashMap<u16, usize> = HashMap::new();
    for one in &seen {
        accepted.extend(one.accepted.iter().cloned());
        for (status, count) in &one.statuses {
            *statuses.entry(*status).or_default() += count;
        }
    }
    eprintln!("submissions by status: {statuses:?}; 503s of /readyz by node: {not_ready:?}");
    assert!(statuses.get(&503).copied().unwrap_or(0) > 0, "{statuses:?}");
    assert!(
        seen.iter().any(|one| one.retry_after_seen),
        "503 says when to retry"
    );
    assert!(
        not_ready.iter().all(|&n| n > 0),
        "each node's /readyz is not ready while the database is away: {not_ready:?}"
    );
    assert!(accepted.len() > 20, "{statuses:?}");
    for server in &servers {
        let start = Instant::now();
        while server.get("/readyz").await.status() != 200 {
            assert!(
                start.elapsed() < HANG_GUARD,
                "ready again after the restart; its log ends: {}",
                server
                    .logs()
                    .lines()
                    .rev()
                    .take(40)
                    .collect::<Vec<_>>()
                    .join("\n")
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }
    let api = &servers[0];
    let start = Instant::now();
    let jobs = loop {
        let jobs = all_jobs(api).await;
        if jobs.iter().all(|job| job["status"] == "succeeded") {
            break jobs;
        }
        assert!(start.elapsed() < HANG_GUARD, "the jobs do not all succeed");
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    let stored: HashSet<&str> = jobs.iter().map(|job| job["id"].as_str().unwrap()).collect();
    assert_eq!(stored.len(), jobs.len(), "no job listed twice");
    for id in &accepted {
        assert!(stored.contains(id.as_str()), "accepted job {id} is there");
    }
    let extra = jobs.len() - accepted.len();
    assert!(
        extra <= statuses.get(&503).copied().unwrap_or(0),
        "a job the client was not told of is one whose 202 the outage cut off"
    );
    // Both nodes append to one log: each job's results were stored once, by one run.
    let logs = api.logs();
    for id in &stored {
        let stores = logs.matches(&format!("results stored job={id}")).count();
        assert_eq!(
            stores,
            1,
            "job {id}'s results were stored {stores} times:\n{}",
            logs.lines()
                .filter(|line| line.contains(id))
                .collect::<Vec<_>>()
                .join("\n")
        );
    }
}

/// Two worker nodes of one worker each work side by side: over a queue of short jobs
/// they are busy with ≥ 1.8 runs at once on average, where one node has at most one —
/// the throughput of two nodes against one's, counted in runs rather than timed, so that
/// the two cores this machine shares between both runs, PostgreSQL and the test do not
/// decide it (BENCHMARKS.md has the jobs-per-second figures). A run is busy from its
/// `run started` to its `results stored` in the nodes' log (which the three nodes of one
/// database append to): computing, then writing and committing its trace.
#[tokio::test]
async fn two_worker_nodes_run_side_by_side_at_1_8_times_one_nodes_runs() {
    let db = TestDb::fresh();
    let api = node(&db, &["--role", "api"]).await;
    let _workers = [
        node(&db, &["--role", "worker", "--workers", "1"]).await,
        node(&db, &["--role", "worker", "--workers", "1"]).await,
    ];
    alive_nodes(&api, 3).await;
    // 10 simulated s: about a tenth of a second of computing each.
    let mut ids = Vec::new();
    for _ in 0..60 {
        ids.push(
            api.jobs()
                .submit_scenario(json!({"duration_s": 10.0}))
                .await,
        );
    }
    for id in &ids {
        let job = api.jobs().wait_finished(id).await;
        assert_eq!(job["status"], "succeeded");
    }
    let log = api.logs();
    let at = |line: &str| unix_s(line.split_whitespace().next().unwrap());
    let job_of = |line: &str| {
        line.split_whitespace()
            .find_map(|word| word.strip_prefix("job="))
            .unwrap()
            .to_string()
    };
    let mut started = HashMap::new();
    let mut runs = Vec::new();
    for line in log.lines() {
        if line.contains("run started") {
            started.insert(job_of(line), at(line));
        } else if line.contains("results stored") {
            let begun = started[&job_of(line)];
            runs.push((begun, at(line)));
        }
    }
    assert_eq!(runs.len(), 60, "every run is in the log once");
    let first = runs.iter().map(|r| r.0).fold(f64::MAX, f64::min);
    let last = runs.iter().map(|r| r.1).fold(f64::MIN, f64::max);
    let busy: f64 = runs.iter().map(|(s, f)| f - s).sum();
    let side_by_side = busy / (last - first);
    assert!(
        side_by_side >= 1.8,
        "two worker nodes ran {side_by_side:.2} runs at once on average"
    );
}
