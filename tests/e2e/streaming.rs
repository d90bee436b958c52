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
