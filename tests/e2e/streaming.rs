//! Full-resolution traces are streamed: the JSON a piece at a time with the bytes of the
//! whole body, and a client that stops reading costs the server no more than a few pieces.

use serde_json::json;

use crate::harness::TestApp;

/// A point budget no trace reaches: the answer is the whole body, built as one value.
const WHOLE: &str = "max_points=1000000000";

#[tokio::test]
async fn the_streamed_json_is_byte_for_byte_the_whole_body() {
    let app = TestApp::spawn(&[]).await;
    // 20,001 samples: five stored blocks, the last one short.
    let scenario = json!({
        "duration_s": 20,
        "load": { "power_kw": [[0, 10], [10, 10], [10, 45]] },
    });
    let id = app.jobs().submit_scenario(scenario).await;
    assert_eq!(app.jobs().wait_finished(&id).await["status"], "succeeded");
    for query in [
        "",
        "channels=frequency_hz,pressure_mpa",
        "from_s=3.5&to_s=12.25",
        "channels=frequency_hz&from_s=8.1920&to_s=8.1921",
        "from_s=19.999",
        "to_s=0",
        "from_s=30",
    ] {
        let streamed = app.jobs().trace(&id, query).await;
        assert_eq!(streamed.status(), 200, "{query}: {}", streamed.text());
        assert_eq!(streamed.header("content-type"), "application/json");
        let whole = app.jobs().trace(&id, &format!("{query}&{WHOLE}")).await;
        assert_eq!(whole.status(), 200, "{query}: {}", whole.text());
        assert_eq!(streamed.text(), whole.text(), "query {query:?}");
    }
    let full = app.jobs().trace(&id, "").await.expect(200);
    assert_eq!(full["points"], 20_001);
    assert_eq!(
        full["columns"]["frequency_hz"].as_array().unwrap().len(),
        20_001
    );
    let none = app.jobs().trace(&id, "from_s=30").await.expect(200);
    assert_eq!(none["points"], 0);
}

/// The resident memory of process `pid`, kB.
fn resident_kb(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).expect("read status");
    let line = status
        .lines()
        .find(|l| l.starts_with("VmRSS:"))
        .expect("a VmRSS line");
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}

/// Sends `GET path` with `token` and reads only the response head, which a whole body
/// follows once it is built and a streamed one as soon as it starts.
async fn request_and_stop_reading(
    base_url: &str,
    path: &str,
    token: &str,
) -> tokio::net::TcpStream {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let host = base_url.trim_start_matches("http://");
    let mut stream = tokio::net::TcpStream::connect(host).await.expect("connect");
    let request =
        format!("GET {path} HTTP/1.1\r\nHost: {host}\r\nAuthorization: Bearer {token}\r\n\r\n");
    stream.write_all(request.as_bytes()).await.expect("send");
    let mut head = Vec::new();
    let mut byte = [0u8; 1];
    while !head.ends_with(b"\r\n\r\n") {
        stream.read_exact(&mut byte).await.expect("read the head");
        head.push(byte[0]);
    }
    assert!(
        head.starts_with(b"HTTP/1.1 200"),
        "{}",
        String::from_utf8_lossy(&head)
    );
    stream
}

/// Eight clients that take the head of a 400,000-sample trace and read no further: the
/// whole body would be about 150 MB each; streamed, each holds a few pieces.
#[tokio::test]
async fn clients_that_stop_reading_a_full_trace_cost_a_few_pieces_each() {
    const CLIENTS: usize = 8;
    let server = crate::harness::TestServer::start(&["--workers", "1"]).await;
    let scenario = json!({
        "duration_s": 399.999,
        "solver": { "step_s": 1e-4, "output_interval_s": 1e-3 },
    });
    let id = server.jobs().submit_scenario(scenario).await;
    assert_eq!(
        server.jobs().wait_finished(&id).await["status"],
        "succeeded"
    );
    let pid = server.pid();
    let idle = resident_kb(pid);
    let token = server.token().expect("the admin's token");
    let path = format!("/api/v1/jobs/{id}/trace");
    let mut stalled = Vec::with_capacity(CLIENTS);
    for _ in 0..CLIENTS {
        stalled.push(request_and_stop_reading(server.base_url(), &path, token).await);
    }
    // The streams fill what lies between them and their readers, then wait.
    let mut highest = idle;
    for _ in 0..20 {
        highest = highest.max(resident_kb(pid));
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    }
    let growth_mb = (highest - idle) as f64 / 1024.0;
    assert!(
        growth_mb < 64.0,
        "{CLIENTS} stalled clients grew the server by {growth_mb:.1} MB"
    );
    drop(stalled);
    let again = server.jobs().trace(&id, "to_s=1").await.expect(200);
    assert_eq!(again["points"], 1001);
}
