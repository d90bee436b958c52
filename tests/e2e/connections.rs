//! The connections a server holds: each bounded in time (request heads, idle keep-alive,
//! request bodies), a declared body over the limit refused at once, and their number capped
//! so that idle sockets cannot take the descriptors `/healthz` needs. Raw sockets, so that
//! the test sends exactly the bytes it means.

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

use crate::harness::{Api, TestApp, TestServer};
use serde_json::json;

/// Hang guard of every wait for the server to answer or close.
const GUARD: Duration = Duration::from_secs(30);

/// What the server sends before it closes, within the hang guard.
async fn read_to_close(stream: &mut TcpStream) -> String {
    let mut received = Vec::new();
    tokio::time::timeout(GUARD, async {
        let mut buffer = [0u8; 8192];
        // A reset after the answer counts as the close.
        while let Ok(read @ 1..) = stream.read(&mut buffer).await {
            received.extend_from_slice(&buffer[..read]);
        }
    })
    .await
    .expect("the server closes the connection within the hang guard");
    String::from_utf8_lossy(&received).into_owned()
}

fn address(api: &Api) -> SocketAddr {
    api.base_url()
        .trim_start_matches("http://")
        .parse()
        .expect("a test server's address")
}

async fn connect(api: &Api) -> TcpStream {
    TcpStream::connect(address(api)).await.expect("connect")
}

/// A request for `/healthz` on a new connection that closes after its answer.
const HEALTHZ: &[u8] = b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n";

/// `/healthz` on a new connection: its status line.
async fn healthz(api: &Api) -> String {
    let mut stream = connect(api).await;
    stream.write_all(HEALTHZ).await.expect("send");
    let answer = read_to_close(&mut stream).await;
    answer.lines().next().unwrap_or_default().to_string()
}

/// A POST of a scenario body with these `headers` and the first `body` bytes.
fn scenario_post(api: &Api, headers: &str, body: &str) -> Vec<u8> {
    format!(
        "POST /api/v1/scenarios HTTP/1.1\r\nHost: 127.0.0.1\r\nAuthorization: Bearer {}\r\n\
         Content-Type: application/json\r\n{headers}\r\n{body}",
        api.token().expect("the test client has a token")
    )
    .into_bytes()
}

#[tokio::test]
async fn a_half_sent_request_head_is_closed_after_the_header_timeout() {
    let app = TestApp::spawn(&["--header-timeout-s", "1", "--idle-timeout-s", "600"]).await;
    let mut stream = connect(&app).await;
    stream
        .write_all(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n")
        .await
        .expect("send half a head");
    assert_eq!(
        read_to_close(&mut stream).await,
        "",
        "closed without an answer"
    );
}

#[tokio::test]
async fn an_idle_keep_alive_connection_is_closed_after_the_idle_timeout() {
    let app = TestApp::spawn(&["--idle-timeout-s", "1", "--header-timeout-s", "600"]).await;
    let mut stream = connect(&app).await;
    stream
        .write_all(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
        .await
        .expect("send");
    let answer = read_to_close(&mut stream).await;
    assert!(answer.starts_with("HTTP/1.1 200"), "{answer}");
    assert!(
        !answer.to_ascii_lowercase().contains("connection: close"),
        "kept alive until idle: {answer}"
    );
}

#[tokio::test]
async fn a_request_body_that_stalls_is_answered_408_after_the_body_timeout() {
    let app = TestApp::spawn(&["--body-timeout-s", "1"]).await;
    let mut stream = connect(&app).await;
    let request = scenario_post(&app, "Content-Length: 100\r\n", "{\"name\"");
    stream.write_all(&request).await.expect("send");
    let answer = read_to_close(&mut stream).await;
    assert!(answer.starts_with("HTTP/1.1 408"), "{answer}");
    assert!(answer.contains("body-timeout"), "{answer}");
}

#[tokio::test]
async fn a_declared_content_length_over_the_limit_is_refused_at_once() {
    let app = TestApp::spawn(&["--body-timeout-s", "600"]).await;
    let mut stream = connect(&app).await;
    let request = scenario_post(&app, "Content-Length: 100000000\r\n", "");
    stream.write_all(&request).await.expect("send");
    // Within the hang guard, well before the body timeout: nothing of the body is awaited.
    let answer = read_to_close(&mut stream).await;
    assert!(answer.starts_with("HTTP/1.1 413"), "{answer}");
}

#[tokio::test]
async fn an_open_event_stream_outlives_the_idle_and_body_timeouts() {
    let app = TestApp::spawn(&[
        "--idle-timeout-s",
        "1",
        "--body-timeout-s",
        "1",
        "--workers",
        "1",
    ])
    .await;
    // An hour simulated: several times the 3 s below at the chosen step, however fast
    // the machine (the 1000 s of long_scenario ran in under 3 s).
    let id = app
        .jobs()
        .submit_scenario(json!({ "duration_s": 3600, "solver": { "output_interval_s": 0.01 } }))
        .await;
    let mut stream = app.jobs().events(&id).await;
    tokio::time::sleep(Duration::from_secs(3)).await;
    // The cancel's status is sent after both timeouts have passed: the stream still
    // carries it.
    app.jobs().cancel(&id).await.expect(200);
    let cancelled = tokio::time::timeout(GUARD, async {
        while let Some((kind, data)) = stream.next().await {
            if kind == "status" && data["status"] == "cancelled" {
                return true;
            }
        }
        false
    })
    .await
    .expect("the stream ends within the hang guard");
    assert!(cancelled, "the stream carried the cancel");
}

#[tokio::test]
async fn at_the_connection_cap_a_new_connection_waits_until_one_closes() {
    let app = TestApp::spawn(&["--max-connections", "50", "--header-timeout-s", "600"]).await;
    let mut idle = Vec::new();
    for _ in 0..49 {
        idle.push(connect(&app).await);
    }
    assert_eq!(healthz(&app).await, "HTTP/1.1 200 OK", "the 50th answers");

    idle.push(connect(&app).await);
    let mut waiting = connect(&app).await;
    waiting.write_all(HEALTHZ).await.expect("send");
    let mut first = [0u8; 1];
    let early = tokio::time::timeout(Duration::from_secs(1), waiting.read(&mut first)).await;
    assert!(
        early.is_err(),
        "the 51st connection waits while 50 are open"
    );

    drop(idle.pop());
    let answer = read_to_close(&mut waiting).await;
    assert!(
        answer.starts_with("HTTP/1.1 200"),
        "answered once one closed: {answer}"
    );
}

#[tokio::test]
async fn healthz_answers_while_2000_idle_sockets_are_open() {
    let app = TestApp::spawn(&["--header-timeout-s", "600"]).await;
    let idle = open_idle(&app, 2_000).await;
    assert_eq!(healthz(&app).await, "HTTP/1.1 200 OK");
    drop(idle);
}

/// `count` connections that send nothing.
async fn open_idle(api: &Api, count: usize) -> Vec<TcpStream> {
    let mut idle = Vec::with_capacity(count);
    for _ in 0..count {
        idle.push(connect(api).await);
    }
    idle
}

/// The numbers in BENCHMARKS.md: `/healthz` latency on fresh connections while 19,000
/// idle sockets are open on the binary (the test process's own descriptor limit, 20,000
/// here, bounds how many it can hold). Run with
/// `cargo test --release -p server --test e2e healthz_latency -- --ignored --nocapture`.
#[tokio::test]
#[ignore = "a measurement: opens 19,000 sockets"]
async fn healthz_latency_while_19000_idle_sockets_are_open() {
    let server = TestServer::start(&["--header-timeout-s", "600"]).await;
    let opening = Instant::now();
    let idle = open_idle(&server, 19_000).await;
    let opened_s = opening.elapsed().as_secs_f64();
    let mut latencies_ms = Vec::new();
    for _ in 0..200 {
        let started = Instant::now();
        assert_eq!(healthz(&server).await, "HTTP/1.1 200 OK");
        latencies_ms.push(started.elapsed().as_secs_f64() * 1e3);
    }
    latencies_ms.sort_by(f64::total_cmp);
    let at = |q: f64| latencies_ms[((latencies_ms.len() - 1) as f64 * q) as usize];
    println!(
        "{} idle sockets opened in {opened_s:.1} s; /healthz over 200 fresh connections: \
         median {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        idle.len(),
        at(0.5),
        at(0.99),
        at(1.0)
    );
    assert!(at(0.5) < 50.0, "median under 50 ms");
}
