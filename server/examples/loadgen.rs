//! A small load generator for the csdlab service (BENCHMARKS.md, section "Server").
//! It only talks to the URL it is given, which must be a server on this machine.
//!
//! ```text
//! cargo run --release -p server --example loadgen -- --url http://127.0.0.1:8080 post --rate 200 --seconds 10
//! cargo run --release -p server --example loadgen -- --url http://127.0.0.1:8080 throughput --jobs 200
//! cargo run --release -p server --example loadgen -- --url http://127.0.0.1:8080 trace --repeat 50
//! cargo run --release -p server --example loadgen -- --url http://127.0.0.1:8080 stalled --pid PID
//! cargo run --release -p server --example loadgen -- --url http://127.0.0.1:8080 readers --clients 4
//! cargo run --release -p server --example loadgen -- --url http://127.0.0.1:8080 busy --jobs 2
//! ```
//!
//! A server that requires sign-in takes an API token: `--token` or `CSDLAB_TOKEN`.

use std::time::{Duration, Instant};

use clap::{Parser, Subcommand};
use serde_json::{Value, json};

#[derive(Parser)]
struct Args {
    /// The server, on loopback; for `post`, several nodes' URLs separated by commas,
    /// which requests take in turn.
    #[arg(long, default_value = "http://127.0.0.1:8080")]
    url: String,
    /// An API token (`csdlab token create --user bench --role editor`), sent as a bearer.
    #[arg(long, env = "CSDLAB_TOKEN")]
    token: Option<String>,
    #[command(subcommand)]
    bench: Bench,
}

#[derive(Subcommand)]
enum Bench {
    /// POST /api/v1/jobs at a fixed rate; reports the latency distribution.
    Post {
        #[arg(long, default_value_t = 100.0)]
        rate: f64,
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
    },
    /// Submits a short job every `gap_ms` to idle workers, one at a time, and reports how
    /// long each waited in the queue: `started_at − created_at`, both the database's
    /// clock (a worker's wake-up and claim).
    Pickup {
        #[arg(long, default_value_t = 200)]
        jobs: usize,
        #[arg(long, default_value_t = 50)]
        gap_ms: u64,
    },
    /// Submits short jobs at once and waits for all; reports jobs per second.
    Throughput {
        #[arg(long, default_value_t = 200)]
        jobs: usize,
        /// Simulated seconds per job.
        #[arg(long, default_value_t = 1.0)]
        duration_s: f64,
    },
    /// Runs `b737-mission` once, then times its CSV and its reduced JSON trace.
    Trace {
        #[arg(long, default_value_t = 30)]
        repeat: usize,
    },
    /// Runs one long job, then opens `clients` connections that each ask for its whole
    /// trace as JSON and never read; reports the server's resident memory (VmRSS of
    /// `--pid`) idle and at its highest while they hang.
    Stalled {
        /// The server's process id, to read /proc/PID/status.
        #[arg(long)]
        pid: u32,
        #[arg(long, default_value_t = 20)]
        clients: usize,
        /// Trace samples of the job, one every 1e-3 simulated s.
        #[arg(long, default_value_t = 2_000_000)]
        samples: u64,
        /// How long the clients hang, s.
        #[arg(long, default_value_t = 20.0)]
        hold_s: f64,
    },
    /// Submits `jobs` long jobs, then times `GET /readyz` and POST while they run.
    Busy {
        #[arg(long, default_value_t = 2)]
        jobs: usize,
        /// Simulated seconds per job (1999 at the default step and interval: 2,000,000 trace
        /// samples and about 10 s of computing).
        #[arg(long, default_value_t = 1999.0)]
        duration_s: f64,
        #[arg(long, default_value_t = 20.0)]
        seconds: f64,
        /// Probes of each kind per second.
        #[arg(long, default_value_t = 10.0)]
        rate: f64,
    },
    /// Runs a job with `samples` trace samples, then has `clients` clients pull its
    /// full-resolution trace (`trace` JSON or `trace.csv`) in a loop while it times
    /// `GET /readyz` and POST.
    /// Issue 13's study figures: a `members`-member study of `duration_s` test-stand runs
    /// (wall time against the members' compute time over the workers), then a
    /// `grid`-member grid study's creation, its members table as CSV and one sorted page.
    Study {
        #[arg(long, default_value_t = 1000)]
        members: u32,
        #[arg(long, default_value_t = 2.0)]
        duration_s: f64,
        /// The server's `--workers`.
        #[arg(long, default_value_t = 2)]
        workers: u32,
        #[arg(long, default_value_t = 10_000)]
        grid: u32,
    },
    Readers {
        #[arg(long, default_value = "trace.csv")]
        trace: String,
        #[arg(long, default_value_t = 4)]
        clients: usize,
        #[arg(long, default_value_t = 2_000_000)]
        samples: usize,
        #[arg(long, default_value_t = 20.0)]
        seconds: f64,
        /// Probes of each kind per second.
        #[arg(long, default_value_t = 10.0)]
        rate: f64,
    },
}

/// The resident memory of process `pid`, kB.
fn resident_kb(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let line = status.lines().find(|l| l.starts_with("VmRSS:")).unwrap();
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}

/// Opens a connection, sends `GET path` (with the bearer `token`, if any) and never reads
/// the answer.
async fn stalled_request(url: &str, path: &str, token: Option<&str>) -> tokio::net::TcpStream {
    use tokio::io::AsyncWriteExt;
    let host = url.trim_start_matches("http://");
    let mut stream = tokio::net::TcpStream::connect(host).await.unwrap();
    let authorization = token.map_or(String::new(), |t| format!("Authorization: Bearer {t}\r\n"));
    let request = format!("GET {path} HTTP/1.1\r\nHost: {host}\r\n{authorization}\r\n");
    stream.write_all(request.as_bytes()).await.unwrap();
    stream
}

fn percentile(sorted: &[Duration], p: f64) -> Duration {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn report(name: &str, mut samples: Vec<Duration>) {
    samples.sort();
    println!(
        "{name}: n={} p50={:.2?} p90={:.2?} p99={:.2?} max={:.2?}",
        samples.len(),
        percentile(&samples, 0.5),
        percentile(&samples, 0.9),
        percentile(&samples, 0.99),
        samples[samples.len() - 1],
    );
}

async fn submit(client: &reqwest::Client, url: &str, body: &Value) -> Value {
    let response = client
        .post(format!("{url}/api/v1/jobs"))
        .json(body)
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), 202, "{}", response.text().await.unwrap());
    response.json().await.unwrap()
}

async fn get_json(client: &reqwest::Client, url: &str) -> Value {
    client.get(url).send().await.unwrap().json().await.unwrap()
}

async fn wait_finished(client: &reqwest::Client, url: &str, id: &str) -> Value {
    loop {
        let job = get_json(client, &format!("{url}/api/v1/jobs/{id}")).await;
        if matches!(
            job["status"].as_str(),
            Some("succeeded" | "failed" | "cancelled")
        ) {
            return job;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

async fn any_with_status(client: &reqwest::Client, url: &str, status: &str) -> bool {
    let page = get_json(
        client,
        &format!("{url}/api/v1/jobs?status={status}&limit=1"),
    )
    .await;
    !page["items"].as_array().unwrap().is_empty()
}

/// Seconds since midnight of an RFC 3339 UTC timestamp (a run never spans midnight here).
fn seconds_of_day(timestamp: &Value) -> f64 {
    let time = timestamp
        .as_str()
        .unwrap()
        .split('T')
        .nth(1)
        .unwrap()
        .trim_end_matches('Z');
    let parts: Vec<f64> = time.split(':').map(|p| p.parse().unwrap()).collect();
    parts[0] * 3600.0 + parts[1] * 60.0 + parts[2]
}

/// `GET /readyz` and `POST /api/v1/jobs` (a job of 0.01 simulated s), each `rate` times a
/// second until `stop`, one after another on its own thread, runtime and connections, so
/// that the probes are not queued behind this process's other clients.
struct Probes {
    readyz: std::thread::JoinHandle<Timings>,
    post: std::thread::JoinHandle<Timings>,
}

/// Each probe's latency and when it was sent (since the start); how many were not 2xx.
type Timings = (Vec<(Duration, Duration)>, usize);

impl Probes {
    fn start(url: &str, token: Option<&str>, rate: f64, begun: Instant, stop: Instant) -> Probes {
        let probe = |path: &'static str, post: bool| {
            let (token, url) = (token.map(str::to_string), url.to_string());
            let probing = async move {
                let client = new_client(token.as_deref());
                let body = json!({ "scenario": { "duration_s": 0.01 } });
                let period = Duration::from_secs_f64(1.0 / rate);
                let (mut latencies, mut failed) = (Vec::new(), 0);
                let mut next = Instant::now();
                while next < stop {
                    tokio::time::sleep_until(next.into()).await;
                    let request = if post {
                        client.post(format!("{url}{path}")).json(&body)
                    } else {
                        client.get(format!("{url}{path}"))
                    };
                    let sent = Instant::now();
                    let status = request.send().await.map_or(0, |r| r.status().as_u16());
                    latencies.push((sent.elapsed(), sent - begun));
                    failed += usize::from(!(200..300).contains(&status));
                    next += period;
                }
                (latencies, failed)
            };
            std::thread::spawn(move || {
                tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .build()
                    .unwrap()
                    .block_on(probing)
            })
        };
        Probes {
            readyz: probe("/readyz", false),
            post: probe("/api/v1/jobs", true),
        }
    }

    /// Waits for the probes; prints each kind's distribution and its five slowest.
    fn report(self) {
        for (name, thread) in [
            ("GET /readyz", self.readyz),
            ("POST /api/v1/jobs", self.post),
        ] {
            let (mut latencies, failed) = thread.join().unwrap();
            println!("{name}: {failed} not 2xx");
            latencies.sort();
            let slowest: Vec<String> = latencies
                .iter()
                .rev()
                .take(5)
                .map(|(latency, at)| format!("{latency:.2?} at {:.1} s", at.as_secs_f64()))
                .collect();
            println!("{name}: slowest {}", slowest.join(", "));
            report(
                name,
                latencies.into_iter().map(|(latency, _)| latency).collect(),
            );
        }
    }
}

/// A client that sends the bearer `token`, if any, with every request.
fn new_client(token: Option<&str>) -> reqwest::Client {
    let mut headers = reqwest::header::HeaderMap::new();
    if let Some(token) = token {
        headers.insert(
            reqwest::header::AUTHORIZATION,
            format!("Bearer {token}").parse().unwrap(),
        );
    }
    reqwest::Client::builder()
        .default_headers(headers)
        .build()
        .unwrap()
}

#[tokio::main]
async fn main() {
    let args = Args::parse();
    let client = new_client(args.token.as_deref());
    let urls: Vec<String> = args
        .url
        .split(',')
        .map(|url| url.trim_end_matches('/').to_string())
        .collect();
    let url = urls[0].clone();
    match args.bench {
        Bench::Pickup { jobs, gap_ms } => {
            let body = json!({ "scenario": { "duration_s": 0.01 } });
            let mut waits = Vec::with_capacity(jobs);
            for _ in 0..jobs {
                let job = submit(&client, &url, &body).await;
                let job = wait_finished(&client, &url, job["id"].as_str().unwrap()).await;
                let wait = seconds_of_day(&job["started_at"]) - seconds_of_day(&job["created_at"]);
                waits.push(Duration::from_secs_f64(wait.max(0.0)));
                tokio::time::sleep(Duration::from_millis(gap_ms)).await;
            }
            println!("{jobs} jobs, one at a time, {gap_ms} ms apart, to idle workers");
            report("queued to started", waits);
        }
        Bench::Post { rate, seconds } => {
            let body = json!({ "scenario": { "duration_s": 0.01 } });
            let count = (rate * seconds) as usize;
            let period = Duration::from_secs_f64(1.0 / rate);
            let start = Instant::now();
            let mut tasks = Vec::with_capacity(count);
            for n in 0..count {
                // Open loop: requests leave on schedule whether or not earlier ones returned.
                tokio::time::sleep_until((start + period * n as u32).into()).await;
                let url = urls[n % urls.len()].clone();
                let (client, body) = (client.clone(), body.clone());
                tasks.push(tokio::spawn(async move {
                    let sent = Instant::now();
                    let response = client
                        .post(format!("{url}/api/v1/jobs"))
                        .json(&body)
                        .send()
                        .await;
                    (
                        sent.elapsed(),
                        response.map(|r| r.status().as_u16()).unwrap_or(0),
                    )
                }));
            }
            let mut latencies = Vec::with_capacity(count);
            let mut refused = 0;
            for task in tasks {
                let (latency, status) = task.await.unwrap();
                latencies.push(latency);
                refused += usize::from(status != 202);
            }
            println!(
                "POST /api/v1/jobs at {rate}/s for {seconds} s over {} node(s): {refused} not \
                 accepted",
                urls.len()
            );
            report("latency", latencies);
        }
        Bench::Throughput { jobs, duration_s } => {
            let body = json!({ "scenario": { "duration_s": duration_s } });
            let mut ids = Vec::with_capacity(jobs);
            for _ in 0..jobs {
                ids.push(
                    submit(&client, &url, &body).await["id"]
                        .as_str()
                        .unwrap()
                        .to_string(),
                );
            }
            // Poll lightly (the client shares the machine), then read every job once.
            while any_with_status(&client, &url, "queued").await
                || any_with_status(&client, &url, "running").await
            {
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
            // The server's own timestamps bound the work: first start to last finish.
            let (mut first_start, mut last_finish, mut compute_s) = (f64::MAX, f64::MIN, 0.0);
            for id in &ids {
                let job = wait_finished(&client, &url, id).await;
                assert_eq!(job["status"], "succeeded");
                first_start = first_start.min(seconds_of_day(&job["started_at"]));
                last_finish = last_finish.max(seconds_of_day(&job["finished_at"]));
                compute_s += job["duration_s"].as_f64().unwrap();
            }
            let busy = last_finish - first_start;
            println!(
                "{jobs} jobs of {duration_s} simulated s: {busy:.2} s from first start to last \
                 finish, {:.1} jobs/s, mean run {:.1} ms",
                jobs as f64 / busy,
                compute_s / jobs as f64 * 1e3
            );
        }
        Bench::Trace { repeat } => {
            let presets = get_json(&client, &format!("{url}/api/v1/presets")).await;
            let b737 = presets
                .as_array()
                .unwrap()
                .iter()
                .find(|p| p["name"] == "b737-mission")
                .unwrap();
            let job = submit(&client, &url, &json!({ "scenario": b737["scenario"] })).await;
            let id = job["id"].as_str().unwrap();
            let job = wait_finished(&client, &url, id).await;
            println!(
                "b737-mission computed in {:.3} s",
                job["duration_s"].as_f64().unwrap()
            );
            for (name, path) in [
                ("trace.csv", format!("/api/v1/jobs/{id}/trace.csv")),
                (
                    "trace?max_points=2000",
                    format!("/api/v1/jobs/{id}/trace?max_points=2000"),
                ),
            ] {
                let mut times = Vec::with_capacity(repeat);
                let mut bytes = 0;
                for _ in 0..repeat {
                    let sent = Instant::now();
                    let body = client
                        .get(format!("{url}{path}"))
                        .send()
                        .await
                        .unwrap()
                        .bytes()
                        .await
                        .unwrap();
                    times.push(sent.elapsed());
                    bytes = body.len();
                }
                println!("{name}: {bytes} bytes");
                report(name, times);
            }
        }
        Bench::Stalled {
            pid,
            clients,
            samples,
            hold_s,
        } => {
            // A coarser step than the default keeps the run short; the trace is the same size.
            let scenario = json!({
                "duration_s": (samples - 1) as f64 * 1e-3,
                "solver": { "step_s": 1e-4, "output_interval_s": 1e-3 },
            });
            let job = submit(&client, &url, &json!({ "scenario": scenario })).await;
            let id = job["id"].as_str().unwrap();
            let job = wait_finished(&client, &url, id).await;
            assert_eq!(job["status"], "succeeded", "{job}");
            tokio::time::sleep(Duration::from_secs(1)).await;
            let idle = resident_kb(pid);
            let path = format!("/api/v1/jobs/{id}/trace");
            let mut connections = Vec::with_capacity(clients);
            for _ in 0..clients {
                connections.push(stalled_request(&url, &path, args.token.as_deref()).await);
            }
            let start = Instant::now();
            let mut peak = idle;
            while start.elapsed().as_secs_f64() < hold_s {
                peak = peak.max(resident_kb(pid));
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
            drop(connections);
            println!(
                "{clients} stalled clients of a {}-sample trace: VmRSS idle {:.1} MB, \
                 highest {:.1} MB over {hold_s} s, growth {:.1} MB",
                samples,
                idle as f64 / 1024.0,
                peak as f64 / 1024.0,
                (peak - idle) as f64 / 1024.0
            );
        }
        Bench::Busy {
            jobs,
            duration_s,
            seconds,
            rate,
        } => {
            let body = json!({ "scenario": { "duration_s": duration_s } });
            for _ in 0..jobs {
                submit(&client, &url, &body).await;
            }
            while !any_with_status(&client, &url, "running").await {
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
            let begun = Instant::now();
            let stop = begun + Duration::from_secs_f64(seconds);
            let probes = Probes::start(&url, args.token.as_deref(), rate, begun, stop);
            tokio::time::sleep_until(stop.into()).await;
            let running = get_json(
                &client,
                &format!("{url}/api/v1/jobs?status=running&limit=100"),
            )
            .await;
            println!(
                "{jobs} jobs of {duration_s} simulated s submitted; {} running at the end",
                running["items"].as_array().unwrap().len()
            );
            probes.report();
        }
        Bench::Study {
            members,
            duration_s,
            workers,
            grid,
        } => study(&client, &url, members, duration_s, workers, grid).await,
        Bench::Readers {
            trace,
            clients,
            samples,
            seconds,
            rate,
        } => {
            // 1e-4 s between samples at the default 1e-5 s step, the first at 0.
            let duration_s = (samples - 1) as f64 * 1e-4;
            let scenario = json!({
                "duration_s": duration_s,
                "solver": { "output_interval_s": 1e-4 },
            });
            let job = submit(&client, &url, &json!({ "scenario": scenario })).await;
            let id = job["id"].as_str().unwrap().to_string();
            let job = wait_finished(&client, &url, &id).await;
            assert_eq!(job["status"], "succeeded", "{job}");
            let begun = Instant::now();
            let stop = begun + Duration::from_secs_f64(seconds);
            let pullers: Vec<_> = (0..clients)
                .map(|_| {
                    let (client, trace) =
                        (client.clone(), format!("{url}/api/v1/jobs/{id}/{trace}"));
                    tokio::spawn(async move {
                        let (mut pulls, mut bytes) = (0, 0);
                        while Instant::now() < stop {
                            let mut response = client.get(&trace).send().await.unwrap();
                            assert_eq!(response.status(), 200);
                            // Counted, not kept: a body of 600 MB held and copied as it
                            // grows took CPU from the server it measures.
                            bytes = 0;
                            while let Some(chunk) = response.chunk().await.unwrap() {
                                bytes += chunk.len();
                            }
                            pulls += 1;
                        }
                        (pulls, bytes)
                    })
                })
                .collect();
            let probes = Probes::start(&url, args.token.as_deref(), rate, begun, stop);
            let mut pulls = 0;
            let mut bytes = 0;
            for puller in pullers {
                let (n, size) = puller.await.unwrap();
                pulls += n;
                bytes = size;
            }
            println!("{trace}: {bytes} bytes");
            println!("{clients} clients, {pulls} full {trace} of {samples} samples in {seconds} s");
            probes.report();
        }
    }
}

/// POSTs a study; (its id, seconds the POST took).
async fn create_study(client: &reqwest::Client, url: &str, definition: &Value) -> (String, f64) {
    let sent = Instant::now();
    let response = client
        .post(format!("{url}/api/v1/studies"))
        .json(definition)
        .send()
        .await
        .unwrap();
    let took = sent.elapsed().as_secs_f64();
    assert_eq!(response.status(), 202, "{}", response.text().await.unwrap());
    let study: Value = response.json().await.unwrap();
    (study["id"].as_str().unwrap().to_string(), took)
}

/// Seconds between two of the server's RFC 3339 UTC times of one day.
fn seconds_between(from: &str, to: &str) -> f64 {
    let seconds = |t: &str| {
        let parts: Vec<f64> = t[11..t.len() - 1]
            .split(':')
            .map(|p| p.parse().unwrap())
            .collect();
        parts[0] * 3600.0 + parts[1] * 60.0 + parts[2]
    };
    seconds(to) - seconds(from)
}

async fn study(
    client: &reqwest::Client,
    url: &str,
    members: u32,
    duration_s: f64,
    workers: u32,
    grid: u32,
) {
    let definition = |steps: u32, keep: &str| {
        json!({
            "name": "loadgen",
            "base": {"preset": "test-stand"},
            "parameters": [{"path": "controller.pid.kp", "range": [1e-6, 4e-6], "steps": steps}],
            "design": {"kind": "grid"},
            "keep_traces": keep,
        })
    };
    // The members: the test-stand preset with its duration set.
    let mut stand = serde_json::to_value(sim_core::preset("test-stand").unwrap().scenario).unwrap();
    stand["duration_s"] = duration_s.into();
    let mut run = definition(members, "none");
    run["base"] = json!({ "scenario": stand });
    let (id, _) = create_study(client, url, &run).await;
    let study = loop {
        let study = get_json(client, &format!("{url}/api/v1/studies/{id}")).await;
        if study["status"] != "running" {
            break study;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    let wall_s = seconds_between(
        study["created_at"].as_str().unwrap(),
        study["finished_at"].as_str().unwrap(),
    );
    let mut compute_s = 0.0;
    let mut cursor: Option<String> = None;
    loop {
        let mut page_url = format!("{url}/api/v1/studies/{id}/members?limit=1000");
        if let Some(c) = &cursor {
            page_url.push_str(&format!("&cursor={c}"));
        }
        let page = get_json(client, &page_url).await;
        for m in page["items"].as_array().unwrap() {
            compute_s += m["duration_s"].as_f64().unwrap_or(0.0);
        }
        match page["next_cursor"].as_str() {
            Some(c) => cursor = Some(c.to_string()),
            None => break,
        }
    }
    let ideal = compute_s / workers as f64;
    println!(
        "{members} members of {duration_s} s: wall {wall_s:.2} s, member compute {compute_s:.2} s, \
         / {workers} workers = {ideal:.2} s, ratio {:.3}",
        wall_s / ideal
    );
    // A large grid of short runs: its creation, then, once it has run, its CSV table and
    // one sorted page.
    let mut short = definition(grid, "none");
    short["base"] = json!({"scenario": {"duration_s": 0.05}});
    let (big, create_s) = create_study(client, url, &short).await;
    while get_json(client, &format!("{url}/api/v1/studies/{big}")).await["status"] == "running" {
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    let timed = |path: String| async move {
        let sent = Instant::now();
        let body = client
            .get(format!("{url}{path}"))
            .send()
            .await
            .unwrap()
            .bytes()
            .await
            .unwrap();
        (sent.elapsed().as_secs_f64(), body.len())
    };
    let (csv_s, csv_bytes) = timed(format!("/api/v1/studies/{big}/members.csv")).await;
    let (page_s, page_bytes) = timed(format!(
        "/api/v1/studies/{big}/members?sort=-peak_pressure_mpa&limit=100"
    ))
    .await;
    println!(
        "{grid}-member grid: created in {:.1} ms; members.csv {:.1} ms ({csv_bytes} bytes); \
         a page of 100 members sorted by peak pressure {:.1} ms ({page_bytes} bytes)",
        create_s * 1e3,
        csv_s * 1e3,
        page_s * 1e3
    );
}
