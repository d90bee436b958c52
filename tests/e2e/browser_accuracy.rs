//! A result's accuracy (issue 19) on the page, in a real headless Chromium against the real
//! server: a frequency tolerance typed into the editor's Solver card is sent without a step,
//! and the job view and the job list show the step, where it came from, the tolerance and
//! the estimated error exactly as `GET /api/v1/jobs/{id}` reports them; a fixed step is sent
//! and shown as given, and blanking it sends none again; a tolerance the server refuses shows
//! its 422 beside the field and nothing is submitted. A study's member table shows each
//! member's step and estimated error, and its summary names the least accurate member.
//!
//! Needs Debian's `chromium` and `chromium-driver`, as browser.rs does (and skips, saying
//! so, without them).

use serde_json::{Value, json};

use crate::browser::webdriver::Session;
use crate::browser::{
    HANG_GUARD, browser, choose_preset, console_errors, open_editor, save_screenshot, set_field,
    sign_in_as_admin, submit,
};
use crate::fixtures::id_of;
use crate::harness::TestServer;

/// The page's `formatSetting` (metrics.js): six significant digits, in exponent form below 1e-3.
fn setting(v: f64) -> String {
    let rounded: f64 = format!("{v:.5e}").parse().expect("a number");
    if rounded != 0.0 && rounded.abs() < 1e-3 {
        format!("{rounded:e}")
    } else {
        format!("{rounded}")
    }
}

/// The page's `formatError` (metrics.js): "± 5.0e-7 Hz".
fn error_text(hz: f64) -> String {
    format!("± {hz:.1e} Hz")
}

fn number(value: &Value, what: &str) -> f64 {
    value
        .as_f64()
        .unwrap_or_else(|| panic!("{what} is a number: {value}"))
}

/// Waits until the job view shows job `id`'s accuracy block and returns what it shows: for
/// each `data-accuracy` cell its own text (without the step's source) and its `data-value`.
async fn shown_accuracy(session: &Session, id: &str) -> Value {
    session
        .wait_for(
            "the job view's accuracy block",
            HANG_GUARD,
            &format!(
                "if (location.hash !== '#/jobs/{id}') return null; \
                 const block = document.querySelector('.results #accuracy'); \
                 if (!block || !block.querySelector('[data-accuracy=\"step_s\"]')) return null; \
                 const out = {{}}; \
                 for (const el of block.querySelectorAll('[data-accuracy]')) \
                   out[el.dataset.accuracy] = {{ text: el.firstChild.textContent, value: el.dataset.value ?? null }}; \
                 return out;"
            ),
        )
        .await
}

/// Holds what the job view shows to the job's `accuracy` as the API reports it.
fn assert_shows(shown: &Value, accuracy: &Value) {
    for (key, unit) in [
        ("step_s", "s"),
        ("tolerance_hz", "Hz"),
        ("companion_step_s", "s"),
    ] {
        let api = number(&accuracy[key], key);
        assert_eq!(
            shown[key]["text"],
            format!("{} {unit}", setting(api)),
            "{key} shown as the API's {api}"
        );
        let value: f64 = shown[key]["value"]
            .as_str()
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("{key}'s data-value: {shown}"));
        assert_eq!(value, api, "{key}'s data-value is the API's number");
    }
    let estimate = number(&accuracy["estimated_error_hz"], "estimated_error_hz");
    assert_eq!(
        shown["estimated_error_hz"]["text"],
        error_text(estimate),
        "the estimated error shown as the API's {estimate}"
    );
    assert_eq!(
        shown["step_source"]["text"], accuracy["step_source"],
        "the step's source"
    );
    assert_eq!(shown["why"]["text"], accuracy["why"], "why this step");
    let within = accuracy["within_tolerance"].as_bool().expect("a bool");
    assert_eq!(
        shown["within_tolerance"]["value"],
        within.to_string(),
        "{shown}"
    );
    assert_eq!(
        shown["within_tolerance"]["text"],
        if within {
            "within tolerance"
        } else {
            "outside tolerance"
        },
    );
    let rejected = accuracy["rejected"].as_array().expect("rejected steps");
    assert_eq!(
        shown.get("rejected").is_some(),
        !rejected.is_empty(),
        "rejected steps listed when there are any: {shown}"
    );
}

/// Opens the editor again from the top bar, the scenario it held kept.
async fn back_to_editor(session: &Session) {
    session
        .click(&session.find(".topbar nav a[href=\"#/new\"]").await)
        .await;
    session
        .wait_for(
            "the editor's solver card",
            HANG_GUARD,
            "return document.querySelector('[data-field=\"solver.tolerance_hz\"] input')",
        )
        .await;
}

/// The value the editor's field at `field` shows.
async fn field_value(session: &Session, field: &str) -> Value {
    session
        .execute(
            "return document.querySelector(`[data-field=\"${arguments[0]}\"] input`).value",
            vec![json!(field)],
        )
        .await
}

#[tokio::test]
async fn a_tolerance_typed_into_the_editor_runs_and_the_page_shows_the_accuracy_the_api_reports() {
    let Some(browser) = browser().await else {
        return;
    };
    let session = &browser.session;
    let server = TestServer::start(&[]).await;

    // A short test-stand run at 1e-3 Hz: the step is the server's to choose.
    sign_in_as_admin(session, &server).await;
    open_editor(session, &server).await;
    choose_preset(session, "test-stand").await;
    assert_eq!(
        field_value(session, "solver.tolerance_hz").await,
        "0.01",
        "the preset's tolerance in the form"
    );
    assert_eq!(
        field_value(session, "solver.step_s").await,
        "",
        "the preset gives no step"
    );
    set_field(session, "duration_s", "2").await;
    set_field(session, "solver.tolerance_hz", "1e-3").await;
    let chosen = submit(session).await;
    let job = server.jobs().wait_finished(&chosen).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    let solver = &job["scenario"]["solver"];
    assert_eq!(solver["tolerance_hz"], 1e-3, "the tolerance typed was sent");
    assert!(solver.get("step_s").is_none(), "no step was sent: {solver}");
    let accuracy = &job["accuracy"];
    assert_eq!(accuracy["step_source"], "chosen", "{accuracy}");
    assert_eq!(accuracy["tolerance_hz"], 1e-3, "{accuracy}");
    let shown = shown_accuracy(session, &chosen).await;
    assert_shows(&shown, accuracy);
    session
        .execute(
            "document.querySelector('#accuracy').scrollIntoView({ block: 'center' })",
            vec![],
        )
        .await;
    save_screenshot(session, "job-accuracy.png").await;

    // The job list's column: the same estimate.
    let listed = session
        .wait_for(
            "the job list's estimated error",
            HANG_GUARD,
            &format!(
                "const a = document.querySelector('.job-list li[data-id=\"{chosen}\"] .accuracy'); \
                 return (a && a.textContent) || null"
            ),
        )
        .await;
    let estimate = number(&accuracy["estimated_error_hz"], "estimated_error_hz");
    assert_eq!(listed, error_text(estimate), "the job list's estimate");
    let items = server.jobs().list("limit=10").await.expect(200);
    assert_eq!(
        items["items"][0]["accuracy"]["estimated_error_hz"], accuracy["estimated_error_hz"],
        "the list API reports the estimate the page lists"
    );

    // A fixed step: given, not chosen.
    back_to_editor(session).await;
    set_field(session, "solver.step_s", "5e-5").await;
    let given = submit(session).await;
    let job = server.jobs().wait_finished(&given).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    assert_eq!(job["scenario"]["solver"]["step_s"], 5e-5, "the step typed");
    assert_eq!(job["scenario"]["solver"]["tolerance_hz"], 1e-3);
    let accuracy = &job["accuracy"];
    assert_eq!(accuracy["step_source"], "given", "{accuracy}");
    assert_eq!(accuracy["step_s"], 5e-5, "{accuracy}");
    let shown = shown_accuracy(session, &given).await;
    assert_shows(&shown, accuracy);
    assert_eq!(shown["step_s"]["text"], "5e-5 s");
    assert_eq!(shown["step_source"]["text"], "given");

    // The step typed and then erased: the key is gone, not null or 0.
    back_to_editor(session).await;
    let kept = field_value(session, "solver.step_s").await;
    assert_eq!(
        kept.as_str().and_then(|v| v.parse::<f64>().ok()),
        Some(5e-5),
        "the editor kept the step: {kept}"
    );
    set_field(session, "solver.step_s", "5\u{E003}").await;
    assert_eq!(field_value(session, "solver.step_s").await, "");
    let blanked = submit(session).await;
    let job = server.jobs().wait_finished(&blanked).await;
    assert!(
        job["scenario"]["solver"].get("step_s").is_none(),
        "a blank step sends none: {}",
        job["scenario"]["solver"]
    );
    assert_eq!(job["accuracy"]["step_source"], "chosen");
    assert_shows(&shown_accuracy(session, &blanked).await, &job["accuracy"]);

    // A tolerance the model cannot be held to: the API's message beside the field.
    let problem = server
        .jobs()
        .submit(&json!({ "scenario": { "duration_s": 2.0, "solver": { "tolerance_hz": 5.0 } } }))
        .await
        .expect_problem(422);
    let api_message = problem["errors"]
        .as_array()
        .expect("errors")
        .iter()
        .find(|e| e["field"] == "solver.tolerance_hz")
        .and_then(|e| e["message"].as_str())
        .expect("an error naming solver.tolerance_hz")
        .to_string();
    let before = server.jobs().list_all("", 100).await.len();
    back_to_editor(session).await;
    set_field(session, "solver.tolerance_hz", "5").await;
    session
        .click(&session.find("form.editor button[type=submit]").await)
        .await;
    let beside = session
        .wait_for(
            "the validation message beside the tolerance field",
            HANG_GUARD,
            "const f = document.querySelector('[data-field=\"solver.tolerance_hz\"]'); \
             const m = f.querySelector('.field-error').textContent; \
             return m ? {message: m, invalid: f.querySelector('input').getAttribute('aria-invalid')} : null",
        )
        .await;
    assert_eq!(
        beside["message"], api_message,
        "beside the field: the API's message"
    );
    assert_eq!(beside["invalid"], "true", "the input is marked invalid");
    assert_eq!(
        session.execute("return location.hash", vec![]).await,
        "#/new",
        "a refused tolerance stays in the editor"
    );
    assert_eq!(
        server.jobs().list_all("", 100).await.len(),
        before,
        "nothing was submitted"
    );
    save_screenshot(session, "editor-tolerance-refused.png").await;

    let errors = console_errors(
        session.browser_log().await,
        &server,
        &[("/api/v1/jobs", 422)],
    );
    assert!(errors.is_empty(), "console errors: {errors:#?}");
    browser.session.close().await;
}

#[tokio::test]
async fn a_studys_members_show_their_step_and_estimated_error_and_the_least_accurate_is_named() {
    let Some(browser) = browser().await else {
        return;
    };
    let session = &browser.session;
    let server = TestServer::start(&["--workers", "2"]).await;

    let study = server
        .post_json(
            "/api/v1/studies",
            &json!({
            "name": "wear at 1e-3 Hz",
            "base": { "scenario": { "duration_s": 2.0, "solver": { "tolerance_hz": 1e-3 } } },
            "parameters": [{ "path": "hydraulics.leakage_coefficient", "values": [2e-12, 6e-12, 1e-11] }],
            "design": { "kind": "grid" },
            }),
        )
        .await
        .expect(202);
    let id = id_of(&study);
    let study = server.studies().wait_finished(&id).await;
    assert_eq!(study["status"], "succeeded", "{study}");
    let worst = &study["extremes"]["accuracy.estimated_error_hz"]["max"];
    let worst_member = worst["member"].as_u64().expect("the least accurate member");
    let page = server
        .get(&format!("/api/v1/studies/{id}/members?limit=100"))
        .await
        .expect(200);
    let members = page["items"].as_array().expect("members");
    assert_eq!(members.len(), 3);

    sign_in_as_admin(session, &server).await;
    session.goto(&server.url(&format!("/#/studies/{id}"))).await;
    let summary = session
        .wait_for(
            "the study's least accurate member",
            HANG_GUARD,
            "const p = document.querySelector('#study-accuracy'); \
             return p && document.querySelectorAll('table.members tbody tr').length === 3 \
               && { text: p.textContent, member: p.dataset.member }",
        )
        .await;
    assert_eq!(summary["member"], worst_member.to_string(), "{summary}");
    assert_eq!(
        summary["text"],
        format!(
            "Least accurate: member {worst_member}, estimated error {}",
            error_text(number(&worst["value"], "the largest estimate"))
        ),
    );

    let read_rows = "const keys = [...document.querySelectorAll('table.members thead th')].map(th => th.dataset.key); \
         const at = (tr, key) => tr.children[keys.indexOf(key)].textContent; \
         return [...document.querySelectorAll('table.members tbody tr')].map(tr => \
           ({ index: Number(tr.dataset.index), step: at(tr, 'accuracy.step_s'), \
              error: at(tr, 'accuracy.estimated_error_hz') }))";
    let rows = session.execute(read_rows, vec![]).await;
    let rows = rows.as_array().expect("rows");
    assert_eq!(rows.len(), members.len());
    for row in rows {
        let member = members
            .iter()
            .find(|m| m["index"] == row["index"])
            .expect("a member for each row");
        let metrics = &member["metrics"];
        assert_eq!(
            row["step"],
            format!("{} s", setting(number(&metrics["accuracy.step_s"], "step"))),
            "member {}'s step",
            row["index"]
        );
        assert_eq!(
            row["error"],
            error_text(number(&metrics["accuracy.estimated_error_hz"], "estimate")),
            "member {}'s estimated error",
            row["index"]
        );
    }

    // Sorted by the estimate, largest first: the least accurate member heads the table.
    let sort = "table.members th[data-key=\"accuracy.estimated_error_hz\"] button";
    session.click(&session.find(sort).await).await;
    session.click(&session.find(sort).await).await;
    let first = session
        .wait_for(
            "the table sorted by the estimate, descending",
            HANG_GUARD,
            "const th = document.querySelector('table.members th[data-key=\"accuracy.estimated_error_hz\"]'); \
             return th.getAttribute('aria-sort') === 'descending' \
               && Number(document.querySelector('table.members tbody tr').dataset.index)",
        )
        .await;
    assert_eq!(first.as_u64(), Some(worst_member));
    session
        .execute(
            "const scroller = document.querySelector('table.members').parentElement;              scroller.scrollLeft = scroller.scrollWidth;              scroller.scrollIntoView({ block: 'center' })",
            vec![],
        )
        .await;
    save_screenshot(session, "study-accuracy-members.png").await;
    session
        .execute(
            "document.querySelector('#study-accuracy').scrollIntoView({ block: 'center' })",
            vec![],
        )
        .await;
    save_screenshot(session, "study-accuracy.png").await;

    let errors = console_errors(session.browser_log().await, &server, &[]);
    assert!(errors.is_empty(), "console errors: {errors:#?}");
    browser.session.close().await;
}
