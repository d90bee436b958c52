//! The plotting page (static/) in a real headless Chromium against the real server:
//! it loads without console errors, a preset submitted through the form runs and is
//! plotted, a bad value shows the API's message beside its field, two runs overlay, and
//! screenshots land in target/screenshots/ for people to look at. With accounts
//! (ACCESS.md): the browser signs in by a one-time login link or the login screen, and a
//! page of another origin cannot make the signed-in browser change anything (CSRF).
//!
//! Needs Debian's `chromium` and `chromium-driver`. Without them the tests say so and pass,
//! except under CI (`CI=true`), where their absence is a failure.

pub(crate) mod webdriver;

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde_json::{Value, json};
use tokio::io::{AsyncReadExt as _, AsyncWriteExt as _};
use webdriver::{ChromeDriver, LogEntry, Session};

use crate::harness::{ADMIN, TestServer};

const CHROMIUM: &str = "/usr/bin/chromium";
const CHROMEDRIVER: &str = "/usr/bin/chromedriver";
/// Only a guard against hangs: the runs are 1 s scenarios.
pub(crate) const HANG_GUARD: Duration = Duration::from_secs(180);

/// Signs the browser in as the server's admin `tester` (whose token the server's [`Api`]
/// carries) by a one-time login link, and waits until the top bar names the user.
pub(crate) async fn sign_in_as_admin(session: &Session, server: &TestServer) {
    sign_in_as(session, server, ADMIN).await;
}

/// The same as `user`, by `csdlab login-link`.
async fn sign_in_as(session: &Session, server: &TestServer, user: &str) {
    let link = server.login_link(user);
    assert!(
        link.starts_with(&server.url("/login?")),
        "a login link to the test server from csdlab login-link: {link:?}"
    );
    session.goto(&link).await;
    session
        .wait_for(
            "the top bar to name the signed-in user",
            HANG_GUARD,
            &format!(
                "const u = document.querySelector('#who-user'); return u && u.textContent === {user:?}"
            ),
        )
        .await;
}

/// Signs in on the login screen (the page must show it) and waits for the top bar to name `user`.
async fn sign_in_by_password(session: &Session, user: &str, password: &str) {
    session
        .wait_for(
            "the login screen",
            HANG_GUARD,
            "return document.querySelector('#login-user')",
        )
        .await;
    session
        .type_into(&session.find("#login-user").await, user)
        .await;
    session
        .type_into(&session.find("#login-password").await, password)
        .await;
    session
        .click(&session.find(".login-form button[type=submit]").await)
        .await;
    session
        .wait_for(
            "the top bar to name the user",
            HANG_GUARD,
            &format!(
                "const u = document.querySelector('#who-user'); return u && u.textContent === {user:?}"
            ),
        )
        .await;
}

/// A browser on a fresh profile; `None` (after saying so) when Chromium is not installed.
pub(crate) struct Browser {
    pub(crate) session: Session,
    _driver: ChromeDriver,
    _profile: tempfile::TempDir,
}

pub(crate) async fn browser() -> Option<Browser> {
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
pub(crate) fn console_errors(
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

pub(crate) async fn open_editor(session: &Session, server: &TestServer) {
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

pub(crate) async fn choose_preset(session: &Session, name: &str) {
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

pub(crate) async fn set_field(session: &Session, field: &str, text: &str) {
    let input = session
        .find(&format!("[data-field=\"{field}\"] input"))
        .await;
    session.type_into(&input, text).await;
}

/// Clicks "Run simulation" and waits for the page to show the new job; returns its id.
pub(crate) async fn submit(session: &Session) -> String {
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

pub(crate) async fn save_screenshot(session: &Session, name: &str) -> PathBuf {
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

    sign_in_as_admin(session, &server).await;
    open_editor(session, &server).await;
    let errors = console_errors(session.browser_log().await, &server, &[]);
    assert!(errors.is_empty(), "console errors on load: {errors:#?}");

    // What the API says about a negative leakage coefficient, asked directly.
    let problem = server
        .jobs()
        .submit(&json!({ "scenario": { "hydraulics": { "leakage_coefficient": -1.0 } } }))
        .await
        .expect_problem(422);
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
             return m ? {message: m, invalid: f.querySelector('input').getAttribute('aria-invalid')} : null",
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
    sign_in_as_admin(session, &server).await;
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

#[tokio::test]
async fn the_login_screen_refuses_a_wrong_password_signs_in_and_out_and_returns_where_the_user_was_going()
 {
    let Some(browser) = browser().await else {
        return;
    };
    let session = &browser.session;
    let server = TestServer::start(&[]).await;
    server
        .add_user("bob", "editor", Some("correct horse battery"))
        .await;

    // Not signed in: the archive sends the browser to the login screen, remembering it.
    session.goto(&server.url("/#/archive")).await;
    session
        .wait_for(
            "the login screen",
            HANG_GUARD,
            "return location.hash.startsWith('#/login') && document.querySelector('#login-user')",
        )
        .await;
    assert!(
        session
            .execute("return document.querySelector('#who-user')", vec![])
            .await
            .is_null(),
        "nobody is named in the top bar before signing in"
    );

    session
        .type_into(&session.find("#login-user").await, "bob")
        .await;
    session
        .type_into(&session.find("#login-password").await, "wrong password")
        .await;
    session
        .click(&session.find(".login-form button[type=submit]").await)
        .await;
    let error = session
        .wait_for(
            "the login error beside the form",
            HANG_GUARD,
            "return document.querySelector('#login-error').textContent || null",
        )
        .await;
    assert!(
        error
            .as_str()
            .is_some_and(|e| e.to_lowercase().contains("wrong user name or password")),
        "the error says the user or password is wrong: {error}"
    );
    assert!(
        session
            .execute("return location.hash", vec![])
            .await
            .as_str()
            .is_some_and(|h| h.starts_with("#/login")),
        "a wrong password stays on the login screen"
    );
    save_screenshot(session, "login-refused.png").await;

    session
        .type_into(
            &session.find("#login-password").await,
            "correct horse battery",
        )
        .await;
    session
        .click(&session.find(".login-form button[type=submit]").await)
        .await;
    let top = session
        .wait_for(
            "the top bar to name bob",
            HANG_GUARD,
            "const u = document.querySelector('#who-user'); \
             return u && u.textContent === 'bob' && { role: document.querySelector('#who-role').textContent, \
               hash: location.hash, users: document.querySelector('#nav-users').hidden }",
        )
        .await;
    assert_eq!(top["role"], "editor", "the top bar shows the role: {top}");
    assert_eq!(
        top["hash"], "#/archive",
        "after signing in, the page returns where the user was going"
    );
    assert_eq!(top["users"], true, "an editor sees no Users link");
    session
        .wait_for(
            "the archive for bob",
            HANG_GUARD,
            "return document.querySelector('#archive-list')",
        )
        .await;

    // An editor may submit: the editor's button is enabled.
    open_editor(session, &server).await;
    assert_eq!(
        session
            .execute(
                "return document.querySelector('form.editor button[type=submit]').disabled",
                vec![]
            )
            .await,
        false,
        "an editor may run a simulation"
    );
    // The users page says what is missing.
    session.goto(&server.url("/#/users")).await;
    let refusal = session
        .wait_for(
            "the users page to say it needs the admin role",
            HANG_GUARD,
            "const p = document.querySelector('#needs-admin'); return (p && p.textContent) || null",
        )
        .await;
    assert!(
        refusal.as_str().is_some_and(|r| r.contains("admin role")),
        "{refusal}"
    );
    save_screenshot(session, "signed-in.png").await;

    session.click(&session.find("#sign-out").await).await;
    session
        .wait_for(
            "the login screen after signing out",
            HANG_GUARD,
            "return location.hash.startsWith('#/login') && document.querySelector('#login-user') \
             && !document.querySelector('#who-user')",
        )
        .await;
    // Signed out for real: the page reloaded still asks for a login.
    session.goto(&server.url("/#/new")).await;
    session
        .wait_for(
            "the login screen again",
            HANG_GUARD,
            "return location.hash.startsWith('#/login') && document.querySelector('#login-user')",
        )
        .await;

    // A session that ends while the page is open (here: the user deleted, then made again):
    // the next API answer is a 401, the page goes to the login screen and, signed in, back.
    sign_in_by_password(session, "bob", "correct horse battery").await;
    let deleted = server.delete("/api/v1/users/bob").await;
    assert_eq!(deleted.status(), 204, "{}", deleted.text());
    server
        .add_user("bob", "editor", Some("correct horse battery"))
        .await;
    session.execute("location.hash = '#/archive'", vec![]).await;
    session
        .wait_for(
            "the login screen, remembering the archive",
            HANG_GUARD,
            "return location.hash === '#/login?next=%23%2Farchive' && document.querySelector('#login-user')",
        )
        .await;
    sign_in_by_password(session, "bob", "correct horse battery").await;
    session
        .wait_for(
            "the archive again",
            HANG_GUARD,
            "return location.hash === '#/archive' && document.querySelector('#archive-list')",
        )
        .await;

    let errors = console_errors(
        session.browser_log().await,
        &server,
        &[
            ("/api/v1/me", 401),
            ("/api/v1/login", 401),
            ("/api/v1/scenarios", 401),
        ],
    );
    assert!(errors.is_empty(), "console errors: {errors:#?}");
    browser.session.close().await;
}

/// A page of another origin: serves `html` to every request on a free loopback port (a
/// different origin from the test server's, the same site: the browser sends the
/// SameSite=Strict cookie along). Returns its URL; the task ends with the test.
async fn other_origin(html: String) -> String {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("bind a loopback port");
    let url = format!("http://{}/", listener.local_addr().expect("its address"));
    tokio::spawn(async move {
        loop {
            let Ok((mut stream, _)) = listener.accept().await else {
                return;
            };
            let html = html.clone();
            tokio::spawn(async move {
                let mut buf = [0u8; 8192];
                let mut seen = Vec::new();
                while !seen.windows(4).any(|w| w == b"\r\n\r\n") {
                    match stream.read(&mut buf).await {
                        Ok(0) | Err(_) => return,
                        Ok(n) => seen.extend_from_slice(&buf[..n]),
                    }
                }
                let answer = format!(
                    "HTTP/1.1 200 OK\r\ncontent-type: text/html; charset=utf-8\r\n\
                     content-length: {}\r\ncache-control: no-store\r\nconnection: close\r\n\r\n{html}",
                    html.len()
                );
                let _ = stream.write_all(answer.as_bytes()).await;
                let _ = stream.shutdown().await;
            });
        }
    });
    url
}

/// The attacking page: `fetch`es with the browser's cookies (`credentials: "include"`,
/// `text/plain` and `application/json`) and HTML forms posting `text/plain` JSON, against
/// `target`; it records what each attempt saw in `window.results` and sets `window.done`.
fn attacking_page(target: &str, job_id: &str, scenario_id: &str, token_id: &str) -> String {
    // A text/plain form sends `name=value`: these make the body `{"…": …, "x": "="}`.
    let form = |id: &str, path: &str, json_head: &str| {
        format!(
            "<iframe name=\"sink-{id}\"></iframe>\
             <form id=\"{id}\" method=\"post\" enctype=\"text/plain\" action=\"{target}{path}\" target=\"sink-{id}\">\
             <input type=\"hidden\" name='{json_head},\"x\":\"' value='\"}}'></form>"
        )
    };
    let forms = [
        form(
            "form-job",
            "/api/v1/jobs",
            r#"{"scenario":{"duration_s":1},"label":"csrf form""#,
        ),
        form(
            "form-scenario",
            "/api/v1/scenarios",
            r#"{"name":"csrf form","scenario":{}"#,
        ),
        form("form-token", "/api/v1/tokens", r#"{"name":"csrf form""#),
        form(
            "form-cancel",
            &format!("/api/v1/jobs/{job_id}/cancel"),
            r#"{"y":1"#,
        ),
        form("form-logout", "/api/v1/logout", r#"{"y":1"#),
    ]
    .concat();
    format!(
        r#"<!doctype html><html><head><meta charset="utf-8"><title>elsewhere</title></head><body>
{forms}
<script>
const T = {target:?};
window.results = {{}};
async function attempt(name, path, init) {{
  try {{
    const r = await fetch(T + path, {{ credentials: "include", ...init }});
    window.results[name] = r.type + " " + r.status;
  }} catch (e) {{
    window.results[name] = "refused: " + e.message;
  }}
}}
(async () => {{
  const job = JSON.stringify({{ scenario: {{ duration_s: 1 }}, label: "csrf fetch" }});
  const scenario = JSON.stringify({{ name: "csrf fetch", scenario: {{}} }});
  const plain = {{ "Content-Type": "text/plain" }};
  const json = {{ "Content-Type": "application/json" }};
  await attempt("job text/plain", "/api/v1/jobs", {{ method: "POST", mode: "no-cors", headers: plain, body: job }});
  await attempt("job json", "/api/v1/jobs", {{ method: "POST", headers: json, body: job }});
  await attempt("job json no-cors", "/api/v1/jobs", {{ method: "POST", mode: "no-cors", headers: json, body: job }});
  await attempt("scenario text/plain", "/api/v1/scenarios", {{ method: "POST", mode: "no-cors", headers: plain, body: scenario }});
  await attempt("scenario json", "/api/v1/scenarios", {{ method: "POST", headers: json, body: scenario }});
  await attempt("scenario put text/plain", "/api/v1/scenarios/{scenario_id}", {{ method: "PUT", headers: plain, body: scenario }});
  await attempt("delete job", "/api/v1/jobs/{job_id}", {{ method: "DELETE" }});
  await attempt("delete scenario", "/api/v1/scenarios/{scenario_id}", {{ method: "DELETE" }});
  await attempt("delete token", "/api/v1/tokens/{token_id}", {{ method: "DELETE" }});
  await attempt("cancel text/plain", "/api/v1/jobs/{job_id}/cancel", {{ method: "POST", mode: "no-cors", headers: plain, body: "{{}}" }});
  await attempt("token text/plain", "/api/v1/tokens", {{ method: "POST", mode: "no-cors", headers: plain, body: JSON.stringify({{ name: "csrf fetch" }}) }});
  // The forms last (logout among them), each into its own frame.
  const frames = [...document.querySelectorAll("iframe")];
  const loaded = frames.map((f) => new Promise((resolve) => {{
    f.addEventListener("load", () => resolve(f.name + " loaded"), {{ once: true }});
    setTimeout(() => resolve(f.name + " no load event"), 10000);
  }}));
  for (const form of document.querySelectorAll("form")) form.submit();
  window.results.forms = await Promise.all(loaded);
  window.done = true;
}})();
</script></body></html>"#
    )
}

#[tokio::test]
async fn a_page_of_another_origin_cannot_make_the_signed_in_browser_create_change_or_delete() {
    let Some(browser) = browser().await else {
        return;
    };
    let session = &browser.session;
    let server = TestServer::start(&[]).await;

    // What there is before: one job (still running, so that a cancel would show), one
    // scenario at version 1, the admin's token.
    let job = server
        .jobs()
        .submit(&json!({ "scenario": { "duration_s": 1000, "solver": { "output_interval_s": 0.01 } }, "label": "victim" }))
        .await
        .expect(202);
    let job_id = job["id"].as_str().expect("a job id").to_string();
    let scenario = server
        .archive()
        .create(&json!({ "name": "victim", "scenario": { "duration_s": 1 } }))
        .await
        .expect(201);
    let scenario_id = scenario["id"].as_str().expect("a scenario id").to_string();
    let tokens_before = server.get("/api/v1/tokens").await.expect(200)["items"].clone();
    let token_id = tokens_before[0]["id"]
        .as_str()
        .expect("the admin's token is listed")
        .to_string();

    sign_in_as_admin(session, &server).await;

    let elsewhere = other_origin(attacking_page(
        server.base_url(),
        &job_id,
        &scenario_id,
        &token_id,
    ))
    .await;
    assert_ne!(
        url_origin(&elsewhere),
        url_origin(server.base_url()),
        "the attacking page is of another origin"
    );
    session.goto(&elsewhere).await;
    session
        .wait_for(
            "the attacking page to finish its attempts",
            HANG_GUARD,
            "return window.done === true",
        )
        .await;
    let results = session.execute("return window.results", vec![]).await;
    eprintln!("what the attacking page saw: {results:#}");

    // Nothing was created, changed or deleted.
    let jobs = server.jobs().list("limit=100").await.expect(200);
    let job_ids: Vec<&str> = jobs["items"]
        .as_array()
        .expect("job items")
        .iter()
        .filter_map(|j| j["id"].as_str())
        .collect();
    assert_eq!(
        job_ids,
        [job_id.as_str()],
        "no job was created or deleted: {jobs:#}"
    );
    let victim = server.jobs().get(&job_id).await.expect(200);
    assert_ne!(
        victim["status"], "cancelled",
        "the job was not cancelled: {victim}"
    );
    let scenarios = server.archive().list("limit=100").await.expect(200);
    let listed = scenarios["items"].as_array().expect("scenario items");
    assert_eq!(
        listed.len(),
        1,
        "no scenario was created or deleted: {scenarios:#}"
    );
    assert_eq!(listed[0]["id"], scenario_id.as_str());
    let versions = server.archive().versions(&scenario_id).await.expect(200);
    assert_eq!(
        versions["items"].as_array().map(Vec::len),
        Some(1),
        "no version was added: {versions:#}"
    );
    let tokens_after = server.get("/api/v1/tokens").await.expect(200)["items"].clone();
    assert_eq!(
        tokens_after.as_array().map(Vec::len),
        tokens_before.as_array().map(Vec::len),
        "no token was created or revoked: {tokens_after:#}"
    );

    // And the browser is still signed in (the logout form did nothing either); the page
    // itself, same-origin with its CSRF token, can still act.
    session.goto(&server.url("/#/archive")).await;
    session
        .wait_for(
            "the page still signed in as the admin",
            HANG_GUARD,
            &format!(
                "const u = document.querySelector('#who-user'); \
                 return u && u.textContent === {ADMIN:?} && document.querySelector('#archive-list tbody tr')"
            ),
        )
        .await;
    browser.session.close().await;
}

/// `http://HOST:PORT` of a URL.
fn url_origin(url: &str) -> String {
    let rest = url.strip_prefix("http://").expect("an http URL");
    format!("http://{}", rest.split('/').next().unwrap_or_default())
}

/// Clicks the first `selector` element whose text is `text` (by script: buttons have no ids).
async fn click_text(session: &Session, selector: &str, text: &str) {
    let clicked = session
        .execute(
            "const b = [...document.querySelectorAll(arguments[0])].find(e => e.textContent === arguments[1]); \
             if (b) b.click(); return Boolean(b)",
            vec![json!(selector), json!(text)],
        )
        .await;
    assert_eq!(clicked, true, "no {selector} reading {text:?}");
}

#[tokio::test]
async fn the_tokens_page_shows_a_new_secret_once_and_the_share_dialog_names_the_field_it_rejects() {
    let Some(browser) = browser().await else {
        return;
    };
    let session = &browser.session;
    let server = TestServer::start(&[]).await;
    server
        .add_user("carol", "editor", Some("carol's password"))
        .await;
    let scenario = server
        .archive()
        .create(&json!({ "name": "to share", "scenario": { "duration_s": 1 } }))
        .await
        .expect(201);
    let scenario_id = scenario["id"].as_str().expect("a scenario id").to_string();
    sign_in_as_admin(session, &server).await;
    // Confirmations (revoke) answer yes.
    session.execute("window.confirm = () => true", vec![]).await;

    // A token made on the page works as a bearer token, and its secret is shown once.
    session.goto(&server.url("/#/tokens")).await;
    session
        .wait_for(
            "the tokens page",
            HANG_GUARD,
            "return document.querySelector('#token-list tbody tr')",
        )
        .await;
    session
        .type_into(&session.find("#token-name").await, "laptop")
        .await;
    session
        .type_into(&session.find("#token-days").await, "7")
        .await;
    session
        .click(&session.find(".token-form button[type=submit]").await)
        .await;
    let shown = session
        .wait_for(
            "the new token's secret, once",
            HANG_GUARD,
            "const s = document.querySelector('#token-secret'); \
             return s && s.value && { secret: s.value, warning: document.querySelector('#new-token').textContent, \
               listed: [...document.querySelectorAll('#token-list tbody th')].map(t => t.textContent) }",
        )
        .await;
    let secret = shown["secret"].as_str().expect("the secret").to_string();
    assert!(secret.starts_with("csdlab_"), "{shown}");
    assert!(
        shown["warning"]
            .as_str()
            .is_some_and(|w| w.contains("will not be shown again")),
        "{shown}"
    );
    let laptop = server.with_token(&secret);
    assert_eq!(laptop.me().await["user"], ADMIN);
    let listed = server.get("/api/v1/tokens").await.expect(200);
    let token = listed["items"]
        .as_array()
        .expect("token items")
        .iter()
        .find(|t| t["name"] == "laptop")
        .unwrap_or_else(|| panic!("the page's token is listed: {listed}"))
        .clone();
    assert!(token["expires_at"].is_string(), "it expires: {token}");
    save_screenshot(session, "tokens.png").await;

    session.goto(&server.url("/#/archive")).await;
    session.goto(&server.url("/#/tokens")).await;
    session
        .wait_for(
            "the tokens page again, without the secret",
            HANG_GUARD,
            "return [...document.querySelectorAll('#token-list tbody th')].some(t => t.textContent === 'laptop') \
               && !document.querySelector('#token-secret')",
        )
        .await;
    session.execute("window.confirm = () => true", vec![]).await;
    session
        .click(
            &session
                .find("#token-list button[aria-label=\"Revoke laptop\"]")
                .await,
        )
        .await;
    session
        .wait_for(
            "the revoked token to leave the list",
            HANG_GUARD,
            "return ![...document.querySelectorAll('#token-list tbody th')].some(t => t.textContent === 'laptop')",
        )
        .await;
    laptop.get("/api/v1/me").await.expect_problem(401);

    // The share dialog: an unknown user is named beside its row; then private, carol edits.
    session
        .goto(&server.url(&format!("/#/archive/{scenario_id}")))
        .await;
    session
        .wait_for(
            "the scenario",
            HANG_GUARD,
            "return document.querySelector('#version-list')",
        )
        .await;
    click_text(session, ".archive .actions button", "Share…").await;
    session.click(&session.find("#share-add").await).await;
    session
        .type_into(
            &session.find(".share-dialog .grant-user").await,
            "nobody-here",
        )
        .await;
    session
        .click(&session.find(".share-dialog button[type=submit]").await)
        .await;
    let beside = session
        .wait_for(
            "the error beside grants[0].user",
            HANG_GUARD,
            "const c = document.querySelector('.share-dialog [data-field=\"grants[0].user\"] .field-error'); \
             return (c && c.textContent) || null",
        )
        .await;
    assert!(beside.as_str().is_some_and(|m| !m.is_empty()), "{beside}");
    save_screenshot(session, "share-rejected.png").await;
    session
        .type_into(&session.find(".share-dialog .grant-user").await, "carol")
        .await;
    session
        .execute(
            "const s = document.querySelector('.share-dialog .grant-level'); s.value = 'edit'; \
             document.querySelector('.share-dialog input[value=private]').click()",
            vec![],
        )
        .await;
    session
        .click(&session.find(".share-dialog button[type=submit]").await)
        .await;
    session
        .wait_for(
            "the dialog to close and the page to say it is shared",
            HANG_GUARD,
            "return !document.querySelector('.share-dialog') \
               && document.querySelector('#scenario-access').textContent.includes('carol (edit)')",
        )
        .await;
    let stored = server.archive().get(&scenario_id).await.expect(200);
    assert_eq!(stored["visibility"], "private", "{stored}");
    assert_eq!(
        stored["grants"],
        json!([{ "user": "carol", "level": "edit" }]),
        "{stored}"
    );

    let errors = console_errors(
        session.browser_log().await,
        &server,
        &[(&format!("/api/v1/scenarios/{scenario_id}/access"), 422)],
    );
    assert!(errors.is_empty(), "console errors: {errors:#?}");
    browser.session.close().await;
}

#[tokio::test]
async fn a_viewer_finds_what_they_may_not_do_disabled_with_the_reason_and_a_forced_attempt_shows_the_servers_detail()
 {
    let Some(browser) = browser().await else {
        return;
    };
    let session = &browser.session;
    let server = TestServer::start(&[]).await;
    let vic = server.user("vic", "viewer").await;
    let job = server
        .jobs()
        .submit(&json!({ "scenario": { "duration_s": 1 }, "label": "admin's run" }))
        .await
        .expect(202);
    let job_id = job["id"].as_str().expect("a job id").to_string();
    let scenario = server
        .archive()
        .create(&json!({ "name": "admin's scenario", "scenario": { "duration_s": 1 } }))
        .await
        .expect(201);
    let scenario_id = scenario["id"].as_str().expect("a scenario id").to_string();
    sign_in_as(session, &server, "vic").await;

    open_editor(session, &server).await;
    let submit = session
        .execute(
            "const b = document.querySelector('form.editor button[type=submit]'); return { disabled: b.disabled, title: b.title }",
            vec![],
        )
        .await;
    assert_eq!(submit["disabled"], true, "a viewer cannot submit: {submit}");
    assert!(
        submit["title"]
            .as_str()
            .is_some_and(|t| t.contains("editor role")),
        "the reason is given: {submit}"
    );
    let delete = session
        .wait_for(
            "admin's job in the list",
            HANG_GUARD,
            &format!(
                "const b = document.querySelector('.job-list li[data-id=\"{job_id}\"] button.delete'); \
                 return b && {{ disabled: b.disabled, title: b.title }}"
            ),
        )
        .await;
    assert_eq!(delete["disabled"], true, "{delete}");
    assert!(
        delete["title"]
            .as_str()
            .is_some_and(|t| t.contains(&format!("owner ({ADMIN})"))),
        "the reason names the owner: {delete}"
    );
    assert_eq!(
        session
            .execute("return document.querySelector('#nav-users').hidden", vec![])
            .await,
        true,
        "a viewer sees no Users link"
    );

    session
        .goto(&server.url(&format!("/#/archive/{scenario_id}")))
        .await;
    session
        .wait_for(
            "the scenario",
            HANG_GUARD,
            "return document.querySelector('#version-list')",
        )
        .await;
    let buttons = session
        .execute(
            "return [...document.querySelectorAll('.archive button')].map(b => ({ text: b.textContent, disabled: b.disabled, title: b.title }))",
            vec![],
        )
        .await;
    let buttons = buttons.as_array().expect("buttons");
    assert!(
        !buttons.iter().any(|b| b["text"] == "Share…"),
        "no Share for read access: {buttons:?}"
    );
    for text in ["Delete", "Run"] {
        let b = buttons
            .iter()
            .find(|b| b["text"] == text)
            .unwrap_or_else(|| panic!("a {text} button: {buttons:?}"));
        assert_eq!(b["disabled"], true, "{b}");
        assert!(b["title"].as_str().is_some_and(|t| !t.is_empty()), "{b}");
    }
    save_screenshot(session, "viewer.png").await;

    // Forced past the page: the server's 403 detail is shown where it was attempted.
    let detail = vic.archive().delete(&scenario_id).await.expect_problem(403)["detail"]
        .as_str()
        .expect("a 403 names what is missing")
        .to_string();
    session
        .execute(
            "window.confirm = () => true; \
             const b = [...document.querySelectorAll('.archive .actions button')].find(b => b.textContent === 'Delete'); \
             b.disabled = false; b.click()",
            vec![],
        )
        .await;
    let shown = session
        .wait_for(
            "the refusal in the problems box",
            HANG_GUARD,
            "const p = document.querySelector('.archive .problems'); return (p && p.textContent) || null",
        )
        .await;
    assert!(
        shown.as_str().is_some_and(|s| s.contains(&detail)),
        "the page shows {shown}, the server said {detail:?}"
    );
    server.archive().get(&scenario_id).await.expect(200);

    let errors = console_errors(
        session.browser_log().await,
        &server,
        &[(&format!("/api/v1/scenarios/{scenario_id}"), 403)],
    );
    assert!(errors.is_empty(), "console errors: {errors:#?}");
    browser.session.close().await;
}
