//! Recorded profiles (issue 18) on the page, in a real headless Chromium against the real
//! server: a generated N2 recording pasted into the editor's "From a recording" panel is
//! previewed (count, worst deviation, the recording and its decimated line on one plot),
//! used and run, and the job holds the very breakpoints a job given the same spec over the
//! API holds, with the file's SHA-256; the job and archive views show where the profile came
//! from. A file with bad rows shows each row's problem in the panel and nothing is submitted.
//!
//! Needs Debian's `chromium` and `chromium-driver`, as browser.rs does (and skips, saying
//! so, without them).

use std::fmt::Write as _;

use rand::rngs::StdRng;
use rand::{Rng as _, SeedableRng as _};
use serde_json::{Value, json};
use sha2::{Digest as _, Sha256};

use crate::browser::webdriver::Session;
use crate::browser::{
    HANG_GUARD, browser, console_errors, open_editor, save_screenshot, set_field, sign_in_as_admin,
    submit,
};
use crate::fixtures::id_of;
use crate::harness::TestServer;

const N2_CARD: &str = "fieldset[data-profile=\"engine.n2_rpm\"]";
/// The run is short: the recording's breakpoints are what is compared, not the flight.
const RUN_S: f64 = 2.0;

/// The N2 of the generated flight, in % of the rated speed: ground idle, a take-off, a
/// reduction to climb power, then a slow oscillation about it.
fn n2_percent(t: f64) -> f64 {
    let between = |t0: f64, t1: f64, a: f64, b: f64| a + (b - a) * (t - t0) / (t1 - t0);
    match t {
        t if t < 120.0 => 60.0,
        t if t < 180.0 => between(120.0, 180.0, 60.0, 95.0),
        t if t < 300.0 => 95.0,
        t if t < 420.0 => between(300.0, 420.0, 95.0, 80.0),
        t => 80.0 + 1.5 * (2.0 * std::f64::consts::PI * (t - 420.0) / 90.0).sin(),
    }
}

/// Ten minutes of N2 in % at 16 Hz, header `time,N2`, with uniform noise of ±0.04 %.
fn n2_recording() -> String {
    let mut rng = StdRng::seed_from_u64(18);
    let mut csv = String::from("time,N2\n");
    for i in 0..600 * 16 {
        let t = f64::from(i) / 16.0;
        let n2 = n2_percent(t) + rng.random_range(-0.04..0.04);
        writeln!(csv, "{t},{n2:.3}").unwrap();
    }
    csv
}

/// The recording spec the test fills the panel with (the page sends its time unit and unit
/// always, and leaves the options it is not given to the server's defaults).
fn spec_of(csv: &str) -> Value {
    json!({
        "csv": csv,
        "name": "flight-042.csv",
        "time_column": "time",
        "value_column": "N2",
        "time_unit": "s",
        "unit": "%",
        "tolerance": 0.1,
    })
}

fn sha256_hex(text: &str) -> String {
    format!("{:x}", Sha256::digest(text.as_bytes()))
}

fn card(control: &str) -> String {
    format!("{N2_CARD} {control}")
}

/// Puts `csv` into the N2 panel's text area as a paste does: the value changes and the page
/// hears one `input` event (typing 9,600 rows key by key through WebDriver would take minutes).
async fn paste_recording(session: &Session, csv: &str) {
    session
        .click(&session.find(&card("details.recording > summary")).await)
        .await;
    session
        .execute(
            "const area = document.querySelector(arguments[0]); \
             area.focus(); area.value = arguments[1]; \
             area.dispatchEvent(new Event('input', { bubbles: true }));",
            vec![json!(card(".rec-csv")), json!(csv)],
        )
        .await;
}

/// Fills the N2 panel's options as [`spec_of`] has them.
async fn fill_options(session: &Session) {
    for (control, text) in [
        (".rec-name", "flight-042.csv"),
        (".rec-time_column", "time"),
        (".rec-value_column", "N2"),
        (".rec-tolerance", "0.1"),
    ] {
        session
            .type_into(&session.find(&card(control)).await, text)
            .await;
    }
    session
        .click(&session.find(&card(".rec-unit option[value=\"%\"]")).await)
        .await;
}

/// Scrolls the element `css` to the top of its scrolling box, for a screenshot to show it.
async fn scroll_to(session: &Session, css: &str) {
    session
        .execute(
            "document.querySelector(arguments[0]).scrollIntoView({ block: 'start' })",
            vec![json!(css)],
        )
        .await;
}

#[tokio::test]
async fn a_recording_pasted_on_the_page_previews_runs_and_holds_the_apis_breakpoints_and_the_files_hash()
 {
    let Some(browser) = browser().await else {
        return;
    };
    let session = &browser.session;
    let server = TestServer::start(&[]).await;
    let csv = n2_recording();

    // What the API answers for the same spec, asked directly.
    let preview = server
        .post_json(
            "/api/v1/recordings/preview",
            &json!({ "quantity": "n2", "recording": spec_of(&csv) }),
        )
        .await
        .expect(200);
    let breakpoints = preview["breakpoints"]
        .as_array()
        .expect("breakpoints")
        .len();
    let samples = preview["samples"].as_array().expect("samples").len();
    let deviation = preview["source"]["max_deviation"]
        .as_f64()
        .expect("max_deviation");
    assert!(
        breakpoints > 2 && breakpoints < 9600 && deviation <= 0.1,
        "a decimated recording within its tolerance: {}",
        preview["source"]
    );

    sign_in_as_admin(session, &server).await;
    open_editor(session, &server).await;
    set_field(session, "duration_s", &RUN_S.to_string()).await;
    paste_recording(session, &csv).await;
    fill_options(session).await;
    session
        .click(&session.find(&card(".rec-preview")).await)
        .await;
    let shown = session
        .wait_for(
            "the preview's count and deviation, and its plot",
            HANG_GUARD,
            &format!(
                "const c = document.querySelector('{count}'); \
                 const u = window.csdlab.plots['recording-n2']; \
                 if (!c || !u) return null; \
                 const drawn = (i) => Array.from(u.data[i]).filter((v) => v !== null).length; \
                 return {{ count: c.textContent, \
                          deviation: document.querySelector('{dev}').textContent, \
                          summary: document.querySelector('{summary}').textContent, \
                          samples: drawn(1), breakpoints: drawn(2), \
                          canvas: Boolean(u.root.querySelector('canvas')) }}",
                count = card(".rec-count"),
                dev = card(".rec-deviation"),
                summary = card(".rec-summary"),
            ),
        )
        .await;
    assert_eq!(
        shown["count"],
        format!("{breakpoints} breakpoints"),
        "{shown}"
    );
    assert!(
        shown["summary"]
            .as_str()
            .is_some_and(|s| s.contains(&format!("from {} rows", preview["source"]["rows"]))),
        "the row count: {shown}"
    );
    let shown_deviation: f64 = shown["deviation"]
        .as_str()
        .and_then(|d| d.strip_suffix(" %"))
        .and_then(|d| d.parse().ok())
        .unwrap_or_else(|| panic!("the worst deviation in %: {shown}"));
    assert!(
        (shown_deviation - deviation).abs() <= 1e-5 * deviation.max(1e-3),
        "the worst deviation shown {shown_deviation}, the API's {deviation}"
    );
    assert_eq!(
        (shown["samples"].as_u64(), shown["breakpoints"].as_u64()),
        (Some(samples as u64), Some(breakpoints as u64)),
        "the plot holds the recording and the decimated line: {shown}"
    );
    assert_eq!(shown["canvas"], true, "the plot is drawn");
    scroll_to(session, &card(".rec-summary")).await;
    save_screenshot(session, "recording-preview.png").await;

    session.click(&session.find(&card(".rec-use")).await).await;
    session
        .wait_for(
            "the card to hold the recording",
            HANG_GUARD,
            &format!(
                "const p = document.querySelector('{held}'); \
                 return p && p.textContent === 'from recording flight-042.csv: {breakpoints} breakpoints'",
                held = card(".rec-held"),
            ),
        )
        .await;
    let job_id = submit(session).await;
    let job = server.jobs().wait_finished(&job_id).await;
    assert_eq!(job["status"], "succeeded", "{}", job["error"]);

    // The same spec over the API, on the same preset and duration.
    let presets = server.get("/api/v1/presets").await.expect(200);
    let mut scenario = presets
        .as_array()
        .and_then(|p| p.iter().find(|p| p["name"] == "b737-mission"))
        .expect("the b737-mission preset")["scenario"]
        .clone();
    scenario["duration_s"] = json!(RUN_S);
    scenario["engine"]["n2_rpm"] = spec_of(&csv);
    let api_id = server.jobs().submit_scenario(scenario).await;
    let api_job = server.jobs().wait_finished(&api_id).await;
    assert_eq!(api_job["status"], "succeeded", "{}", api_job["error"]);

    let page_n2 = &job["scenario"]["engine"];
    assert_eq!(
        page_n2["n2_rpm"], api_job["scenario"]["engine"]["n2_rpm"],
        "the page's job and the API's job hold the same breakpoints"
    );
    assert_eq!(
        page_n2["n2_rpm"], preview["breakpoints"],
        "the job holds the previewed breakpoints"
    );
    assert_eq!(page_n2["n2_source"]["sha256"], sha256_hex(&csv));
    assert_eq!(page_n2["n2_source"]["file"], "flight-042.csv");
    assert_eq!(page_n2["n2_source"]["rows"], preview["source"]["rows"]);

    // The job view says where the profile came from.
    let short = &sha256_hex(&csv)[..12];
    let provenance = session
        .wait_for(
            "the job view's provenance",
            HANG_GUARD,
            "const t = document.querySelector('.provenance-card [data-quantity=\"n2\"]'); \
             if (!t) return null; \
             const v = (k) => t.querySelector(`tr[data-key=\"${k}\"] td`).textContent; \
             return { file: v('file'), sha: v('SHA-256'), breakpoints: v('breakpoints'), rows: v('rows') }",
        )
        .await;
    assert_eq!(
        provenance,
        json!({ "file": "flight-042.csv", "sha": short, "breakpoints": breakpoints.to_string(),
                "rows": preview["source"]["rows"].to_string() }),
    );
    scroll_to(session, ".provenance-card").await;
    save_screenshot(session, "recording-job.png").await;

    // Archived, the resolved scenario (breakpoints and provenance) shows its provenance, and
    // loads into the editor as breakpoints that name their recording.
    let archived = server
        .post_json(
            "/api/v1/scenarios",
            &json!({ "name": "flight 042", "scenario": job["scenario"] }),
        )
        .await
        .expect(201);
    session
        .goto(&server.url(&format!("/#/archive/{}", id_of(&archived))))
        .await;
    session
        .wait_for(
            "the archived version's provenance",
            HANG_GUARD,
            &format!(
                "const c = document.querySelector('#version-detail .provenance-card tr[data-key=\"SHA-256\"] td'); \
                 return c && c.textContent === '{short}'"
            ),
        )
        .await;
    session
        .click(&session.find("#version-list tbody tr button").await)
        .await;
    let origin = session
        .wait_for(
            "the editor's card naming the recording",
            HANG_GUARD,
            &format!(
                "const o = document.querySelector('{origin}'); \
                 return o && document.querySelectorAll('{rows}').length === {breakpoints} && o.textContent",
                origin = card(".rec-origin"),
                rows = card(".breakpoints tbody tr"),
            ),
        )
        .await;
    assert!(
        origin
            .as_str()
            .is_some_and(|o| o.contains("flight-042.csv") && o.contains(short)),
        "{origin}"
    );

    let errors = console_errors(session.browser_log().await, &server, &[]);
    assert!(errors.is_empty(), "console errors: {errors:#?}");
    browser.session.close().await;
}

#[tokio::test]
async fn a_recording_with_bad_rows_shows_each_rows_problem_in_the_panel_and_nothing_is_submitted() {
    let Some(browser) = browser().await else {
        return;
    };
    let session = &browser.session;
    let server = TestServer::start(&[]).await;

    // Ten seconds at 16 Hz; line 12 (header included) has a blank N2, line 77 one of 220 %.
    let mut csv = String::from("time,N2\n");
    for i in 0..160 {
        let t = f64::from(i) / 16.0;
        let line = i + 2;
        let n2 = match line {
            12 => String::new(),
            77 => "220".to_string(),
            _ => "60.0".to_string(),
        };
        writeln!(csv, "{t},{n2}").unwrap();
    }
    let problem = server
        .post_json(
            "/api/v1/recordings/preview",
            &json!({ "quantity": "n2", "recording": spec_of(&csv) }),
        )
        .await
        .expect_problem(422);
    let messages: Vec<String> = problem["errors"]
        .as_array()
        .expect("errors")
        .iter()
        .filter(|e| e["field"] == "recording.csv")
        .filter_map(|e| e["message"].as_str().map(str::to_string))
        .collect();
    for row in ["row 12, column \"N2\"", "row 77, column \"N2\""] {
        assert!(
            messages.iter().any(|m| m.starts_with(row)),
            "the API names {row}: {messages:?}"
        );
    }

    sign_in_as_admin(session, &server).await;
    open_editor(session, &server).await;
    paste_recording(session, &csv).await;
    fill_options(session).await;
    session
        .click(&session.find(&card(".rec-preview")).await)
        .await;
    let listed = session
        .wait_for(
            "the recording's problems in the panel",
            HANG_GUARD,
            &format!(
                "const items = document.querySelectorAll('{items}'); \
                 return items.length > 0 && Array.from(items, (li) => li.textContent)",
                items = card(".rec-problems li"),
            ),
        )
        .await;
    let listed: Vec<&str> = listed
        .as_array()
        .expect("listed problems")
        .iter()
        .filter_map(Value::as_str)
        .collect();
    assert_eq!(
        listed, messages,
        "every problem of the file, as the API words it"
    );
    save_screenshot(session, "recording-problems.png").await;

    let state = session
        .execute(
            &format!(
                "return {{ use: document.querySelector('{use_}').disabled, \
                          held: Boolean(document.querySelector('{held}')), \
                          table: document.querySelectorAll('{rows}').length, \
                          plot: Boolean(window.csdlab.plots['recording-n2']) }}",
                use_ = card(".rec-use"),
                held = card(".rec-held"),
                rows = card(".breakpoints tbody tr"),
            ),
            vec![],
        )
        .await;
    assert_eq!(
        state["use"], true,
        "a refused recording cannot be used: {state}"
    );
    assert_eq!(
        state["held"], false,
        "the profile keeps its breakpoints: {state}"
    );
    assert!(state["table"].as_u64() > Some(0), "{state}");
    assert_eq!(state["plot"], false, "no preview is drawn: {state}");
    let jobs = server.jobs().list("").await.expect(200);
    assert_eq!(jobs["items"], json!([]), "nothing was submitted");

    let errors = console_errors(
        session.browser_log().await,
        &server,
        &[("/api/v1/recordings/preview", 422)],
    );
    assert!(errors.is_empty(), "console errors: {errors:#?}");
    browser.session.close().await;
}
