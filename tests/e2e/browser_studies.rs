//! The Studies view (issue 14) in a real headless Chromium against the real server: a
//! study defined through the form runs and is read on the page, and what the page shows
//! equals what the API answers. Short test-stand and load-steps runs keep it quick.
//!
//! Needs Debian's `chromium` and `chromium-driver`, as browser.rs does (and skips, saying
//! so, without them).

use std::collections::BTreeSet;

use serde_json::{Value, json};

use crate::browser::webdriver::Session;
use crate::browser::{
    Browser, HANG_GUARD, browser, console_errors, save_screenshot, sign_in_as_admin,
};
use crate::harness::TestServer;

/// Opens `#/studies` and waits for the define form with its presets and parameter rows.
async fn open_define_form(session: &Session, server: &TestServer) {
    session.goto(&server.url("/#/studies")).await;
    session
        .wait_for(
            "the study form",
            HANG_GUARD,
            "return document.querySelector('#study-preset option[value=\"test-stand\"]') \
             && document.querySelectorAll('.study-params .param-row').length === 2 \
             && document.querySelector('.param-path option')",
        )
        .await;
}

async fn choose(session: &Session, select: &str, value: &str) {
    let option = session
        .find(&format!("{select} option[value=\"{value}\"]"))
        .await;
    session.click(&option).await;
}

async fn fill(session: &Session, css: &str, text: &str) {
    session.type_into(&session.find(css).await, text).await;
}

/// The `n`th parameter row's control (1-based), e.g. `row(1, ".param-low")`.
fn row(n: usize, control: &str) -> String {
    format!(".study-params > .param-row:nth-child({n}) {control}")
}

/// A range parameter in row `n`: its path, from, to (and steps for a grid).
async fn range_parameter(session: &Session, n: usize, path: &str, range: (&str, &str)) {
    choose(session, &row(n, ".param-mode"), "range").await;
    choose(session, &row(n, ".param-path"), path).await;
    fill(session, &row(n, ".param-low"), range.0).await;
    fill(session, &row(n, ".param-high"), range.1).await;
}

/// Clicks "Run study" and waits for the page to open the new study; returns its id.
async fn submit_study(session: &Session) -> String {
    session.click(&session.find("#study-submit").await).await;
    let hash = session
        .wait_for(
            "the page to open the new study",
            HANG_GUARD,
            "return /^#\\/studies\\/[^/?]+/.test(location.hash) && location.hash",
        )
        .await;
    let id = hash
        .as_str()
        .and_then(|h| h.strip_prefix("#/studies/"))
        .expect("a study id in the URL");
    id.split('?').next().unwrap().to_string()
}

/// Waits until the page shows the study finished with every member's mark `mark` drawn.
async fn wait_drawn(session: &Session, mark: &str, members: u64) {
    session
        .wait_for(
            "the finished study with every member drawn",
            HANG_GUARD,
            &format!(
                "return document.querySelector('#study-status')?.textContent === 'succeeded' \
                 && document.querySelectorAll('{mark}').length === {members}"
            ),
        )
        .await;
}

async fn members_of(server: &TestServer, id: &str) -> Vec<Value> {
    let page = server
        .get(&format!("/api/v1/studies/{id}/members?limit=1000"))
        .await
        .expect(200);
    page["items"].as_array().expect("members").clone()
}

fn passed(member: &Value, verdict: &str) -> Option<bool> {
    member["verdicts"]
        .as_array()?
        .iter()
        .find(|v| v["name"] == verdict)?["passed"]
        .as_bool()
}

/// A browser signed in as the admin on the Studies view's define form of a fresh server
/// with two workers; `None` where there is no browser (see `browser`).
async fn on_the_define_form() -> Option<(Browser, TestServer)> {
    let browser = browser().await?;
    let server = TestServer::start(&["--workers", "2"]).await;
    sign_in_as_admin(&browser.session, &server).await;
    open_define_form(&browser.session, &server).await;
    Some((browser, server))
}

#[tokio::test]
async fn a_grid_study_defined_on_the_page_runs_and_its_heatmap_holds_one_cell_per_member() {
    let Some((browser, server)) = on_the_define_form().await else {
        return;
    };
    let session = &browser.session;

    fill(session, "#study-name", "wear × gain").await;
    fill(session, "#study-duration", "0.5").await;
    range_parameter(
        session,
        1,
        "hydraulics.leakage_coefficient",
        ("2e-12", "8e-12"),
    )
    .await;
    fill(session, &row(1, ".param-steps"), "3").await;
    range_parameter(session, 2, "controller.pid.kp", ("1e-6", "4e-6")).await;
    fill(session, &row(2, ".param-steps"), "2").await;
    choose(session, "#study-keep", "all").await;

    // A member the API refuses: its message beside the parameter, naming the member.
    fill(session, &row(1, ".param-low"), "-2e-12").await;
    session.click(&session.find("#study-submit").await).await;
    let beside = session
        .wait_for(
            "the API's message beside the leakage parameter",
            HANG_GUARD,
            &format!(
                "const e = document.querySelector('{}'); return (e && e.textContent) || null",
                row(1, "> .field-error")
            ),
        )
        .await;
    assert!(
        beside
            .as_str()
            .is_some_and(|m| m.starts_with("member 0 (hydraulics.leakage_coefficient): ")),
        "beside the parameter: {beside}"
    );
    assert_eq!(
        session.execute("return location.hash", vec![]).await,
        "#/studies",
        "a refused study stays on the form"
    );
    fill(session, &row(1, ".param-low"), "2e-12").await;
    let count = session
        .execute(
            "return document.querySelector('#study-count').textContent",
            vec![],
        )
        .await;
    assert_eq!(count, "6 members", "the member count before submitting");
    save_screenshot(session, "studies-define.png").await;

    let id = submit_study(session).await;
    let study = server.studies().wait_finished(&id).await;
    assert_eq!(study["status"], "succeeded", "{study}");
    assert_eq!(study["members_total"], 6);
    assert_eq!(
        study["definition"]["parameters"][0],
        json!({"path": "hydraulics.leakage_coefficient", "range": [2e-12, 8e-12], "steps": 3}),
        "the form sent what was typed"
    );
    assert_eq!(study["definition"]["base"]["scenario"]["duration_s"], 0.5);

    wait_drawn(session, ".member-cell", 6).await;
    let members = members_of(&server, &id).await;
    let metric = session
        .execute(
            "const s = document.querySelector('#study-metric'); return [s.value, s.options.length]",
            vec![],
        )
        .await;
    assert_eq!(
        metric[0], "csd_acceptance_margin",
        "the default metric: {metric}"
    );
    assert_eq!(
        metric[1].as_u64(),
        study["extremes"].as_object().map(|e| e.len() as u64),
        "every metric of the study to choose from"
    );
    let cells = session
        .execute(
            "return [...document.querySelectorAll('.member-cell')].map(c => \
               ({index: Number(c.dataset.index), pass: c.classList.contains('pass'), \
                 fail: c.classList.contains('fail')}))",
            vec![],
        )
        .await;
    let cells = cells.as_array().expect("cells");
    let indices: BTreeSet<u64> = cells.iter().filter_map(|c| c["index"].as_u64()).collect();
    assert_eq!(indices, (0..6).collect(), "one cell per member: {cells:?}");
    let verdict = &study["verdicts"]["csd_acceptance"];
    let count_of = |key: &str| cells.iter().filter(|c| c[key] == true).count() as u64;
    assert_eq!(
        Some(count_of("pass")),
        verdict["passed"].as_u64(),
        "{verdict}"
    );
    assert_eq!(
        Some(count_of("fail")),
        verdict["failed"].as_u64(),
        "{verdict}"
    );
    for cell in cells {
        let member = &members[cell["index"].as_u64().unwrap() as usize];
        assert_eq!(
            Some(cell["pass"].as_bool().unwrap()),
            passed(member, "csd_acceptance"),
            "cell {cell} shows member {member}"
        );
    }
    let shown = session
        .execute(
            "return document.querySelector('.verdict-count[data-verdict=\"csd_acceptance\"]').dataset",
            vec![],
        )
        .await;
    assert_eq!(shown["passed"], verdict["passed"].to_string());
    assert_eq!(shown["failed"], verdict["failed"].to_string());
    save_screenshot(session, "studies-heatmap.png").await;

    // The dark scheme (theme: auto → light → dark), then back; each redraws the view.
    for clicks in [2, 1] {
        session
            .execute(
                "window.plotBefore = document.querySelector('svg.study-plot')",
                vec![],
            )
            .await;
        for _ in 0..clicks {
            session.click(&session.find("#theme").await).await;
        }
        session
            .wait_for(
                "the view redrawn in the new scheme",
                HANG_GUARD,
                "const svg = document.querySelector('svg.study-plot'); \
                 return svg && svg !== window.plotBefore \
                   && svg.querySelectorAll('.member-cell').length === 6",
            )
            .await;
        if clicks == 2 {
            save_screenshot(session, "studies-heatmap-dark.png").await;
        }
    }

    // Sorted by a column, descending on a second click: the rows follow the members' margins.
    for _ in 0..2 {
        session
            .click(
                &session
                    .find("table.members th[data-key=\"csd_acceptance_margin\"] button")
                    .await,
            )
            .await;
    }
    let order = session
        .execute(
            "return [...document.querySelectorAll('table.members tbody tr')].map(r => Number(r.dataset.index))",
            vec![],
        )
        .await;
    let margins: Vec<f64> = order
        .as_array()
        .expect("rows")
        .iter()
        .map(|i| {
            let member = &members[i.as_u64().unwrap() as usize];
            member["verdicts"]
                .as_array()
                .unwrap()
                .iter()
                .find(|v| v["name"] == "csd_acceptance")
                .unwrap()["worst_margin"]
                .as_f64()
                .unwrap()
        })
        .collect();
    assert_eq!(margins.len(), 6);
    assert!(
        margins.windows(2).all(|w| w[0] >= w[1]),
        "rows by descending margin: {order} {margins:?}"
    );

    // Two members selected in the table overlay on the compare view.
    for index in [0, 5] {
        session
            .click(
                &session
                    .find(&format!(
                        "table.members tr[data-index=\"{index}\"] input[type=checkbox]"
                    ))
                    .await,
            )
            .await;
    }
    session.click(&session.find("#members-compare").await).await;
    let expected_hash = format!(
        "#/compare/{},{}",
        members[0]["job_id"].as_str().unwrap(),
        members[5]["job_id"].as_str().unwrap()
    );
    session
        .wait_for(
            "the two members on the compare view",
            HANG_GUARD,
            &format!(
                "return location.hash === {expected_hash:?} && window.csdlab.plots.compare \
                 && window.csdlab.plots.compare.series.length === 3"
            ),
        )
        .await;
    session.goto(&server.url(&format!("/#/studies/{id}"))).await;
    wait_drawn(session, ".member-cell", 6).await;

    // Clicking a cell opens that member's job view.
    let job = members[4]["job_id"].as_str().expect("traces kept: all");
    session
        .click(&session.find(".member-cell[data-index=\"4\"]").await)
        .await;
    session
        .wait_for(
            "the member's job view",
            HANG_GUARD,
            &format!("return location.hash === '#/jobs/{job}' && window.csdlab.plots.frequency"),
        )
        .await;

    // The chosen plot and metric are in the study's URL.
    session
        .goto(&server.url(&format!(
            "/#/studies/{id}?plot=parallel&metric=peak_pressure_mpa"
        )))
        .await;
    session
        .wait_for(
            "the study read as parallel coordinates of the peak pressure",
            HANG_GUARD,
            "return document.querySelector('#study-plot-kind')?.value === 'parallel' \
             && document.querySelector('#study-metric').value === 'peak_pressure_mpa' \
             && document.querySelectorAll('.member-line').length === 6",
        )
        .await;

    let errors = console_errors(
        session.browser_log().await,
        &server,
        &[("/api/v1/studies", 422)],
    );
    assert!(errors.is_empty(), "console errors: {errors:#?}");
    browser.session.close().await;
}

#[tokio::test]
async fn a_boundary_study_defined_on_the_page_shows_the_apis_bracket_and_reruns_a_member() {
    let Some((browser, server)) = on_the_define_form().await else {
        return;
    };
    let session = &browser.session;

    fill(session, "#study-name", "how worn may the pump get").await;
    choose(session, "#study-preset", "load-steps").await;
    fill(session, "#study-duration", "1").await;
    choose(session, "#study-design", "boundary").await;
    choose(
        session,
        "#study-boundary-parameter",
        "hydraulics.leakage_coefficient",
    )
    .await;
    fill(session, "#study-boundary-low", "2e-12").await;
    fill(session, "#study-boundary-high", "2e-9").await;
    fill(session, "#study-tolerance", "0.05").await;
    fill(session, "#study-probes", "2").await;
    choose(session, "#study-keep", "none").await;
    let count = session
        .execute(
            "return document.querySelector('#study-count').textContent",
            vec![],
        )
        .await;
    assert!(
        count
            .as_str()
            .is_some_and(|c| c.starts_with("Expected runs: about")),
        "the expected runs before submitting: {count}"
    );

    let id = submit_study(session).await;
    let study = server.studies().wait_finished(&id).await;
    let point = &study["boundary"][0];
    assert_eq!(
        point["crossing"], true,
        "the range holds the crossing: {study}"
    );
    let shown = session
        .wait_for(
            "the boundary's bracket",
            HANG_GUARD,
            "const p = document.querySelector('.boundary-point'); \
             return document.querySelector('#study-status')?.textContent === 'succeeded' && p \
               && {lastPass: p.dataset.lastPass, firstFail: p.dataset.firstFail, \
                   answer: p.querySelector('.boundary-answer').textContent, \
                   probes: p.querySelectorAll('.probe').length}",
        )
        .await;
    let number = |v: &Value| v.as_str().and_then(|s| s.parse::<f64>().ok());
    assert_eq!(
        number(&shown["lastPass"]),
        point["last_pass"].as_f64(),
        "{shown}"
    );
    assert_eq!(
        number(&shown["firstFail"]),
        point["first_fail"].as_f64(),
        "{shown}"
    );
    assert_eq!(
        shown["probes"], point["runs"],
        "every probe listed: {shown}"
    );
    assert!(
        shown["answer"].as_str().is_some_and(|a| a
            .starts_with("largest hydraulics.leakage_coefficient that passes csd_acceptance: ")
            && a.ends_with("m³/(s·Pa)")),
        "the answer in words: {shown}"
    );
    session
        .execute(
            "document.querySelector('.boundary-point').scrollIntoView({block: 'center'})",
            vec![],
        )
        .await;
    save_screenshot(session, "studies-boundary.png").await;

    // A member whose trace was not kept: re-run it with its trace from the page.
    session.click(&session.find(".probe").await).await;
    session.click(&session.find("#rerun-member").await).await;
    session
        .wait_for(
            "the re-run to finish",
            HANG_GUARD,
            "return document.querySelector('#rerun-status')?.textContent.includes('succeeded')",
        )
        .await;
    let kept: Vec<Value> = members_of(&server, &id)
        .await
        .into_iter()
        .filter(|m| m["job_id"].is_string())
        .collect();
    assert_eq!(
        kept.len(),
        1,
        "the re-run member now has its trace: {kept:?}"
    );

    let errors = console_errors(session.browser_log().await, &server, &[]);
    assert!(errors.is_empty(), "console errors: {errors:#?}");
    browser.session.close().await;
}

#[tokio::test]
async fn three_parameters_show_parallel_coordinates_brushing_narrows_the_table_and_a_running_study_is_watched_and_cancelled()
 {
    let Some((browser, server)) = on_the_define_form().await else {
        return;
    };
    let session = &browser.session;

    fill(session, "#study-name", "three gains").await;
    fill(session, "#study-duration", "0.5").await;
    choose(session, "#study-design", "lhs").await;
    fill(session, "#study-samples", "8").await;
    fill(session, "#study-seed", "7").await;
    let leakage = "hydraulics.leakage_coefficient";
    range_parameter(session, 1, leakage, ("2e-12", "8e-12")).await;
    range_parameter(session, 2, "controller.pid.kp", ("1e-6", "4e-6")).await;
    session.click(&session.find("#study-add-param").await).await;
    range_parameter(session, 3, "controller.pid.ki", ("5e-5", "2e-4")).await;
    choose(session, "#study-keep", "none").await;
    let id = submit_study(session).await;
    let study = server.studies().wait_finished(&id).await;
    assert_eq!(study["counts"]["succeeded"], 8, "{study}");
    assert_eq!(study["columns"].as_array().map(Vec::len), Some(3));

    wait_drawn(session, ".member-line", 8).await;
    session
        .wait_for(
            "every member in the table",
            HANG_GUARD,
            "return document.querySelector('#members-count')?.dataset.shown === '8'",
        )
        .await;
    save_screenshot(session, "studies-parallel.png").await;

    // Brush the upper half of the leakage axis, scrolled into view as a user would.
    session
        .execute(
            "document.querySelector('svg.study-plot').scrollIntoView({block: 'center'})",
            vec![],
        )
        .await;
    let axis = session
        .find(&format!(".brush-area[data-path=\"{leakage}\"]"))
        .await;
    session.drag(&axis, (0, -150), (0, 0)).await;
    let brushed = session
        .wait_for(
            "the brush to narrow the table",
            HANG_GUARD,
            &format!(
                "const b = document.querySelector('.pc-axis[data-path=\"{leakage}\"] .brush'); \
                 const shown = document.querySelector('#members-count').dataset.shown; \
                 return b && b.dataset.low && shown !== '8' && {{low: Number(b.dataset.low), \
                   high: Number(b.dataset.high), \
                   rows: [...document.querySelectorAll('table.members tbody tr')].map(r => Number(r.dataset.index))}}"
            ),
        )
        .await;
    let (low, high) = (
        brushed["low"].as_f64().unwrap(),
        brushed["high"].as_f64().unwrap(),
    );
    let expected: BTreeSet<u64> = members_of(&server, &id)
        .await
        .iter()
        .filter(|m| {
            let v = m["parameters"][leakage].as_f64().unwrap();
            v >= low && v <= high
        })
        .map(|m| m["index"].as_u64().unwrap())
        .collect();
    let rows: BTreeSet<u64> = brushed["rows"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(Value::as_u64)
        .collect();
    assert!(
        !expected.is_empty() && expected.len() < 8,
        "the brush holds some members, not all: [{low}, {high}]"
    );
    assert_eq!(rows, expected, "the table holds the brushed members");
    let dimmed = session
        .execute(
            "return document.querySelectorAll('.member-line.dimmed').length",
            vec![],
        )
        .await;
    assert_eq!(dimmed.as_u64(), Some(8 - expected.len() as u64));
    save_screenshot(session, "studies-parallel-brushed.png").await;

    // A long study, watched live and cancelled from the page.
    let long = server
        .post_json(
            "/api/v1/studies",
            &json!({
                "name": "long",
                "base": {"scenario": {"duration_s": 1.0}},
                "parameters": [{"path": "controller.pid.kp", "range": [1e-6, 4e-6], "steps": 200}],
                "design": {"kind": "grid"},
                "keep_traces": "none",
            }),
        )
        .await
        .expect(202);
    let long = long["id"].as_str().expect("an id").to_string();
    session
        .goto(&server.url(&format!("/#/studies/{long}")))
        .await;
    session
        .wait_for(
            "members finishing while the study runs",
            HANG_GUARD,
            "const c = document.querySelector('.count-succeeded'); \
             return document.querySelector('#study-status')?.textContent === 'running' \
               && c && parseInt(c.textContent) >= 2 && document.querySelector('#study-cancel')",
        )
        .await;
    save_screenshot(session, "studies-running.png").await;
    session.click(&session.find("#study-cancel").await).await;
    session
        .wait_for(
            "the page to show the study cancelled",
            HANG_GUARD,
            "return document.querySelector('#study-status')?.textContent === 'cancelled' \
               && !document.querySelector('#study-cancel')",
        )
        .await;
    let cancelled = server
        .get(&format!("/api/v1/studies/{long}"))
        .await
        .expect(200);
    assert_eq!(cancelled["status"], "cancelled", "{cancelled}");
    assert!(
        cancelled["counts"]["succeeded"].as_u64() < Some(200),
        "cancelled mid-study: {cancelled}"
    );

    let errors = console_errors(session.browser_log().await, &server, &[]);
    assert!(errors.is_empty(), "console errors: {errors:#?}");
    browser.session.close().await;
}
