//! The plotting page (static/) in a real headless Chromium against the real server:
//! it loads without console errors, a preset submitted through the form runs and is
//! plotted, a bad value shows the API's message beside its field, two runs overlay, and
//! screenshots land in target/screenshots/ for people to look at.
//!
//! Needs Debian's `chromium` and `chromium-driver`. Without them the tests say so and pass,
//! except under CI (`CI=true`), where their absence is a failure.

mod webdriver;

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde_json::{Value, json};
use webdriver::{ChromeDriver, LogEntry, Session};

use crate::harness::TestServer;

const CHROMIUM: &str = "/usr/bin/chromium";
const CHROMEDRIVER: &str = "/usr/bin/chromedriver";
/// Only a guard against hangs: the runs are 1 s scenarios.
const HANG_GUARD: Duration = Duration::from_secs(180);

/// A browser on a fresh profile; `None` (after saying so) when Chromium is not installed.
struct Browser {
    session: Session,
    _driver: ChromeDriver,
    _profile: tempfile::TempDir,
}

async fn browser() -> Option<Browser> {
    let missing: Vec<&str> = [CHROMIUM, CHROMEDRIVER]
        .into_iter()
        .filter(|p| !Path::new(p).exists())
        .collect();
    if !missing.is_empty() {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "CI=true but {missing:?} missing: .ci/run must apt-get install chromium chromium-driver"
        );
        eprintln!(
            "skipped: chromium not installed ({missing:?} missing; apt-get install chromium chromium-driver)"
        );
        return None;
    }
    let profile = tempfile::tempdir().expect("a temp dir for the browser profile");
    let driver = ChromeDriver::start(Path::new(CHROMEDRIVER)).await;
    let session = driver
        .session(json!({
            "browserName": "chrome",
            "goog:chromeOptions": {
                "binary": CHROMIUM,
                "args": [
                    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                    "--no-first-run", "--disable-background-networking",
                    "--disable-component-update", "--disable-sync", "--window-size=1366,768",
                    format!("--user-data-dir={}", profile.path().display()),
                ],
            },
            "goog:loggingPrefs": { "browser": "ALL" },
        }))
        .await;
    Some(Browser {
        session,
        _driver: driver,
        _profile: profile,
    })
}

/// SEVERE console entries, less network errors for the `(path, status)` answers the test
/// provoked on purpose.
fn console_errors(
    entries: Vec<LogEntry>,
    server: &TestServer,
    expected: &[(&str, u16)],
) -> Vec<LogEntry> {
    entries
        .into_iter()
        .filter(|e| e.level == "SEVERE")
        .filter(|e| {
            !(e.source == "network"
                && expected.iter().any(|(path, status)| {
                    e.message.starts_with(&server.url(path))
                        && e.message.contains(&format!("status of {status} "))
                }))
        })
        .collect()
}

async fn open_editor(session: &Session, server: &TestServer) {
    session.goto(&server.url("/#/new")).await;
    session
        .wait_for(
            "the scenario form with its presets",
            HANG_GUARD,
            "return document.querySelector('#preset option[value=\"load-steps\"]') \
             && document.querySelector('[data-field=\"hydraulics.leakage_coefficient\"] input')",
        )
        .await;
}

async fn choose_preset(session: &Session, name: &str) {
    let option = session
        .find(&format!("#preset option[value=\"{name}\"]"))
        .await;
    session.click(&option).await;
    session
        .wait_for(
            "the preset to fill the form",
            HANG_GUARD,
            &format!("return document.querySelector('#label').value === '{name}'"),
        )
        .await;
}

async fn set_field(session: &Session, field: &str, text: &str) {
    let input = session
        .find(&format!("[data-field=\"{field}\"] input"))
        .await;
    session.type_into(&input, text).await;
}

/// Clicks "Run simulation" and waits for the page to show the new job; returns its id.
async fn submit(session: &Session) -> String {
    let old = session.execute("return location.hash", vec![]).await;
    session
        .click(&session.find("form.editor button[type=submit]").await)
        .await;
    let hash = session
        .wait_for(
            "the page to open the submitted job",
            HANG_GUARD,
            &format!(
                "return location.hash !== {old} && location.hash.startsWith('#/jobs/') \
                 && location.hash"
            ),
        )
        .await;
    hash.as_str()
        .and_then(|h| h.strip_prefix("#/jobs/"))
        .expect("a job id in the URL")
        .to_string()
}

/// Waits until the job view has drawn its frequency plot and returns the plotted values.
async fn plotted_frequency(session: &Session) -> Vec<f64> {
    let values = session
        .wait_for(
            "the frequency plot to hold the trace",
            HANG_GUARD,
            "const u = window.csdlab && window.csdlab.plots.frequency; \
             return u && u.data[1].length > 0 && Array.from(u.data[1])",
        )
        .await;
    values
        .as_array()
        .expect("an array of values")
        .iter()
        .filter_map(Value::as_f64)
        .collect()
}

async fn save_screenshot(session: &Session, name: &str) -> PathBuf {
    let dir = crate::harness::workspace_root().join("target/screenshots");
    std::fs::create_dir_all(&dir).expect("create target/screenshots");
    let path = dir.join(name);
    std::fs::write(&path, session.screenshot().await).expect("write the screenshot");
    eprintln!("screenshot: {}", path.display());
    path
}

#[tokio::test]
async fn page_loads_cleanly_and_shows_the_apis_validation_message_beside_the_field() {
    let Some(browser) = browser().await else {
        return;
    };
    let session = &browser.session;
    let server = TestServer::start(&[]).await;

    open_editor(session, &server).await;
    let errors = console_errors(session.browser_log().await, &server, &[]);
    assert!(errors.is_empty(), "console errors on load: {errors:#?}");

    // What the API says about a negative leakage coefficient, asked directly.
    let problem = server
        .jobs()
        .submit(&json!({ "scenario": { "hydraulics": { "leakage_coefficient": -1.0 } } }))
        .await
        .expect(422);
    let api_message = problem["errors"]
        .as_array()
        .expect("errors")
        .iter()
        .find(|e| e["field"] == "hydraulics.leakage_coefficient")
        .and_then(|e| e["message"].as_str())
        .expect("an error naming hydraulics.leakage_coefficient")
        .to_string();

    set_field(session, "hydraulics.leakage_coefficient", "-1").await;
    session
        .click(&session.find("form.editor button[type=submit]").await)
        .await;
    let shown = session
        .wait_for(
            "the validation message beside the leakage field",
            HANG_GUARD,
            "const f = document.querySelector('[data-field=\"hydraulics.leakage_coefficient\"]'); \
             const m = f.querySelector('.field-error').textContent; \
             return m && {message: m, invalid: f.querySelector('input').getAttribute('aria-invalid')}",
        )
        .await;
    assert!(
        shown["message"]
            .as_str()
            .is_some_and(|m| m.contains(&api_message)),
        "beside the field: {shown}, the API said {api_message:?}"
    );
    assert_eq!(shown["invalid"], "true", "the input is marked invalid");
    assert_eq!(
        session.execute("return location.hash", vec![]).await,
        "#/new",
        "a rejected scenario stays in the editor"
    );

    let errors = console_errors(
        session.browser_log().await,
        &server,
        &[("/api/v1/jobs", 422)],
    );
    assert!(errors.is_empty(), "console errors: {errors:#?}");
    browser.session.close().await;
}

#[tokio::test]
async fn a_preset_submitted_through_the_form_is_plotted_and_two_runs_overlay() {
    let Some(browser) = browser().await else {
        return;
    };
    let session = &browser.session;
    let server = TestServer::start(&[]).await;

    // First run: the load-steps preset shortened to 1 s (before its first step).
    open_editor(session, &server).await;
    choose_preset(session, "load-steps").await;
    set_field(session, "duration_s", "1").await;
    let first = submit(session).await;
    let frequency = plotted_frequency(session).await;
    assert!(!frequency.is_empty(), "the frequency plot holds the trace");
    let mean = frequency.iter().sum::<f64>() / frequency.len() as f64;
    let (min, max) = frequency
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    assert!(
        (mean - 400.0).abs() < 2.0 && min > 390.0 && max < 410.0,
        "frequency near 400 Hz: mean {mean}, min {min}, max {max}"
    );
    let job = server.jobs().get(&first).await.expect(200);
    assert_eq!(job["status"], "succeeded");
    assert_eq!(
        job["scenario"]["duration_s"], 1.0,
        "the form's duration was sent"
    );
    let beside = session
        .execute(
            "return { verdicts: document.querySelectorAll('.results .verdicts li').length, \
                      metrics: document.querySelectorAll('.results .metrics tr').length }",
            vec![],
        )
        .await;
    assert_eq!(
        beside["verdicts"].as_u64(),
        job["verdicts"].as_array().map(|v| v.len() as u64),
        "every verdict beside the plots"
    );
    assert!(
        beside["metrics"].as_u64() > Some(5),
        "metrics beside the plots: {beside}"
    );
    save_screenshot(session, "job.png").await;

    // Zooming in fetches the middle of the run again (from_s/to_s) at full plot resolution.
    session
        .click(&session.find(".zoom-controls button").await)
        .await;
    let window = session
        .wait_for(
            "the zoomed-in window",
            HANG_GUARD,
            "const t = window.csdlab.plots.frequency.data[0]; \
             return t.length > 0 && t[0] > 0.2 && [t[0], t[t.length - 1], t.length]",
        )
        .await;
    assert!(
        window[0].as_f64().is_some_and(|start| start >= 0.24)
            && window[1].as_f64().is_some_and(|end| end <= 0.76),
        "the plot holds the window [0.25, 0.75] s: {window}"
    );

    // The same view in the dark scheme (theme button: auto → light → dark).
    for _ in 0..2 {
        session.click(&session.find("#theme").await).await;
    }
    session
        .wait_for(
            "the dark scheme",
            HANG_GUARD,
            "return document.documentElement.dataset.scheme === 'dark'",
        )
        .await;
    plotted_frequency(session).await;
    save_screenshot(session, "job-dark.png").await;
    session.click(&session.find("#theme").await).await;

    // Second run: the same with three times the leakage, then both overlaid.
    session
        .click(&session.find(".topbar nav a[href=\"#/new\"]").await)
        .await;
    session
        .wait_for(
            "the editor",
            HANG_GUARD,
            "return document.querySelector('[data-field=\"duration_s\"] input')",
        )
        .await;
    set_field(session, "hydraulics.leakage_coefficient", "6e-12").await;
    session
        .type_into(&session.find("#label").await, "load-steps, worn pump")
        .await;
    let second = submit(session).await;
    assert_ne!(first, second);
    plotted_frequency(session).await;

    for id in [&first, &second] {
        let selector = format!(".job-list li[data-id=\"{id}\"] input[type=checkbox]");
        session
            .wait_for(
                "the finished job to be selectable",
                HANG_GUARD,
                &format!("const b = document.querySelector('{selector}'); return b && !b.disabled"),
            )
            .await;
        session.click(&session.find(&selector).await).await;
    }
    session
        .click(&session.find(".compare-bar button").await)
        .await;
    let overlay = session
        .wait_for(
            "the overlay plot",
            HANG_GUARD,
            "const u = window.csdlab.plots.compare; \
             if (!u) return null; \
             return u.series.slice(1).map((s, i) => ({ label: s.label, \
               points: Array.from(u.data[i + 1]).filter(Number.isFinite).length }))",
        )
        .await;
    let series = overlay.as_array().expect("series");
    assert_eq!(series.len(), 2, "two series overlaid: {overlay}");
    assert!(
        series.iter().all(|s| s["points"].as_u64() > Some(0)),
        "both series hold points: {overlay}"
    );
    let differing = session
        .execute(
            "return Array.from(document.querySelectorAll('.params tr.differs code')).map(c => c.textContent)",
            vec![],
        )
        .await;
    assert!(
        differing
            .as_array()
            .is_some_and(|d| d.iter().any(|p| p == "hydraulics.leakage_coefficient")),
        "the leakage coefficient is highlighted as differing: {differing}"
    );
    save_screenshot(session, "compare.png").await;

    let errors = console_errors(session.browser_log().await, &server, &[]);
    assert!(errors.is_empty(), "console errors: {errors:#?}");
    browser.session.close().await;
}
