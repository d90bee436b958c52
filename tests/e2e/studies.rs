//! Studies on the real server: members equal single jobs, invalid definitions stored
//! never, members paged, sorted and tabled, a boundary found to its tolerance.

use std::time::{Duration, Instant};

use serde_json::{Value, json};

use crate::fixtures::{error_fields, id_of};
use crate::harness::{Api, TestApp};

/// How long a study may take before the test calls it hung.
const STUDY_TIMEOUT: Duration = Duration::from_secs(300);

async fn create(api: &Api, definition: &Value) -> String {
    let answer = api.post_json("/api/v1/studies", definition).await;
    let location = answer.header("location").to_string();
    let study = answer.expect(202);
    assert_eq!(location, format!("/api/v1/studies/{}", id_of(&study)));
    id_of(&study)
}

async fn wait_finished(api: &Api, id: &str) -> Value {
    let deadline = Instant::now() + STUDY_TIMEOUT;
    loop {
        let study = api.get(&format!("/api/v1/studies/{id}")).await.expect(200);
        if study["status"] != "running" {
            return study;
        }
        assert!(
            Instant::now() < deadline,
            "study {id} never finished: {study}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

async fn all_members(api: &Api, id: &str, query: &str) -> Vec<Value> {
    let mut members = Vec::new();
    let mut cursor: Option<String> = None;
    loop {
        let mut url = format!("/api/v1/studies/{id}/members?limit=7&{query}");
        if let Some(c) = &cursor {
            url.push_str(&format!("&cursor={c}"));
        }
        let page = api.get(&url).await.expect(200);
        members.extend(page["items"].as_array().unwrap().iter().cloned());
        match page["next_cursor"].as_str() {
            Some(next) => cursor = Some(next.to_string()),
            None => return members,
        }
    }
}

fn grid() -> Value {
    json!({
        "name": "wear × gains",
        "base": {"scenario": {"duration_s": 1.0}},
        "parameters": [
            {"path": "hydraulics.leakage_coefficient", "range": [2e-12, 8e-12], "steps": 3},
            {"path": "controller.pid.kp", "values": [1e-6, 2e-6, 3e-6, 4e-6]},
        ],
        "design": {"kind": "grid"},
        "keep_traces": "all",
    })
}

#[tokio::test]
async fn a_grid_study_gives_each_member_the_results_of_its_single_job() {
    let app = TestApp::spawn(&["--workers", "2"]).await;
    let id = create(&*app, &grid()).await;
    let study = wait_finished(&*app, &id).await;
    assert_eq!(study["status"], "succeeded");
    assert_eq!(study["members_total"], 12);
    assert_eq!(study["counts"]["succeeded"], 12);
    assert_eq!(study["progress"], 1.0);
    let members = all_members(&*app, &id, "").await;
    assert_eq!(members.len(), 12);
    // The study's extremes are the members': the largest peak pressure is a member's own.
    let peak = &study["extremes"]["peak_pressure_mpa"]["max"];
    let at = &members[peak["member"].as_u64().unwrap() as usize];
    assert_eq!(at["metrics"]["peak_pressure_mpa"], peak["value"]);
    for member in &members {
        let leakage = member["parameters"]["hydraulics.leakage_coefficient"].clone();
        let kp = member["parameters"]["controller.pid.kp"].clone();
        let single = app
            .jobs()
            .submit_scenario(json!({
                "duration_s": 1.0,
                "hydraulics": {"leakage_coefficient": leakage},
                "controller": {"pid": {"kp": kp}},
            }))
            .await;
        let single = app.jobs().wait_finished(&single).await;
        let metrics = &single["metrics"];
        for (name, value) in member["metrics"].as_object().unwrap() {
            let expected = name.split('.').fold(metrics, |v, key| &v[key]);
            assert_eq!(value, expected, "member {} {name}", member["index"]);
        }
        for verdict in member["verdicts"].as_array().unwrap() {
            let own = single["verdicts"]
                .as_array()
                .unwrap()
                .iter()
                .find(|v| v["name"] == verdict["name"])
                .unwrap();
            assert_eq!(verdict["passed"], own["passed"]);
            assert_eq!(verdict["worst_margin"], own["worst_margin"]);
        }
        // Kept traces ("all") are jobs of their own, with the single job's trace.
        let kept = member["job_id"].as_str().expect("a kept trace");
        let kept_csv = app.get(&format!("/api/v1/jobs/{kept}/trace.csv")).await;
        let single_csv = app
            .get(&format!("/api/v1/jobs/{}/trace.csv", id_of(&single)))
            .await;
        assert_eq!(
            kept_csv.text(),
            single_csv.text(),
            "member {}",
            member["index"]
        );
    }
    // Member jobs stay out of the job list: only the 12 single jobs are there.
    let listed = app.jobs().list_all("", 100).await;
    assert_eq!(listed.len(), 12);

    let table = app.get(&format!("/api/v1/studies/{id}/members.csv")).await;
    assert_eq!(table.status(), 200);
    assert!(table.header("content-type").starts_with("text/csv"));
    let text = table.text();
    let mut reader = csv::Reader::from_reader(text.as_bytes());
    let header: Vec<String> = reader.headers().unwrap().iter().map(String::from).collect();
    assert_eq!(
        header[..4],
        [
            "index",
            "hydraulics.leakage_coefficient",
            "controller.pid.kp",
            "status"
        ]
    );
    assert_eq!(header.len(), 4 + 19 + 2 * 3);
    let rows: Vec<csv::StringRecord> = reader.records().map(Result::unwrap).collect();
    assert_eq!(rows.len(), 12);
    for (row, member) in rows.iter().zip(&members) {
        let column = header.iter().position(|h| h == "energy.input_kj").unwrap();
        assert_eq!(
            row[column].parse::<f64>().unwrap(),
            member["metrics"]["energy.input_kj"].as_f64().unwrap()
        );
    }

    // Deleting the study removes its members and their jobs.
    let deleted = app.delete(&format!("/api/v1/studies/{id}")).await;
    assert_eq!(deleted.status(), 204);
    app.get(&format!("/api/v1/studies/{id}"))
        .await
        .expect_problem(404);
    let kept = members[0]["job_id"].as_str().unwrap();
    app.get(&format!("/api/v1/jobs/{kept}"))
        .await
        .expect_problem(404);
}

#[tokio::test]
async fn an_invalid_definition_is_refused_whole_with_member_level_paths() {
    let app = TestApp::spawn(&["--max-study-members", "20"]).await;
    let with = |change: &dyn Fn(&mut Value)| {
        let mut d = grid();
        change(&mut d);
        d
    };
    let cases: Vec<(Value, Vec<&str>)> = vec![
        (
            with(&|d| d["parameters"][0]["path"] = "hydraulics.leakage".into()),
            vec!["parameters[0].path"],
        ),
        (
            with(&|d| d["parameters"][1]["values"] = json!([1e-6, "stiff"])),
            vec![
                "members[1].controller.pid.kp",
                "members[3].controller.pid.kp",
                "members[5].controller.pid.kp",
            ],
        ),
        (
            with(&|d| d["parameters"][0]["range"] = json!([-1e-12, 8e-12])),
            vec!["members[0].hydraulics.leakage_coefficient"],
        ),
        (
            with(&|d| d["parameters"][0]["steps"] = json!(6)),
            vec!["design"],
        ),
        (
            with(&|d| d["design"] = json!({"kind": "sobol"})),
            vec!["design"],
        ),
        (
            with(&|d| d["base"] = json!({"preset": "nope"})),
            vec!["base.preset"],
        ),
    ];
    for (definition, fields) in cases {
        let problem = app
            .post_json("/api/v1/studies", &definition)
            .await
            .expect_problem(422);
        let got = error_fields(&problem);
        for field in fields {
            assert!(
                got.iter().any(|f| f == field),
                "{field} not in {got:?}: {problem}"
            );
        }
    }
    let too_many = app
        .post_json(
            "/api/v1/studies",
            &with(&|d| d["parameters"][0]["steps"] = json!(6)),
        )
        .await
        .expect_problem(422);
    assert!(too_many.to_string().contains("24 members"), "{too_many}");
    let listed = app.get("/api/v1/studies").await.expect(200);
    assert_eq!(listed["items"], json!([]), "nothing stored");
}

#[tokio::test]
async fn members_sort_by_any_metric_and_filter_by_status_and_verdict() {
    let app = TestApp::spawn(&["--workers", "2"]).await;
    let mut definition = grid();
    definition["keep_traces"] = "none".into();
    let id = create(&*app, &definition).await;
    wait_finished(&*app, &id).await;
    let by_index = all_members(&*app, &id, "").await;
    assert!(
        by_index.iter().all(|m| m["job_id"].is_null()),
        "keep_traces none"
    );
    for (query, key, descending) in [
        ("sort=peak_pressure_mpa", "peak_pressure_mpa", false),
        ("sort=-energy.leakage_kj", "energy.leakage_kj", true),
        ("sort=csd_acceptance_margin", "csd_acceptance_margin", false),
    ] {
        let sorted = all_members(&*app, &id, query).await;
        assert_eq!(sorted.len(), 12);
        let values: Vec<f64> = sorted
            .iter()
            .map(|m| match key.strip_suffix("_margin") {
                Some(v) => m["verdicts"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .find(|x| x["name"] == v)
                    .unwrap()["worst_margin"]
                    .as_f64()
                    .unwrap(),
                None => m["metrics"][key].as_f64().unwrap(),
            })
            .collect();
        let mut expected = values.clone();
        expected.sort_by(|a, b| {
            if descending {
                b.total_cmp(a)
            } else {
                a.total_cmp(b)
            }
        });
        assert_eq!(values, expected, "{query}");
    }
    assert_eq!(all_members(&*app, &id, "status=succeeded").await.len(), 12);
    assert_eq!(all_members(&*app, &id, "status=queued").await.len(), 0);
    let passed = all_members(&*app, &id, "verdict=csd_acceptance")
        .await
        .len();
    let failed = all_members(&*app, &id, "verdict=!csd_acceptance")
        .await
        .len();
    assert_eq!(passed + failed, 12);
    let problem = app
        .get(&format!(
            "/api/v1/studies/{id}/members?sort=nope&verdict=x&status=y"
        ))
        .await
        .expect_problem(422);
    assert_eq!(error_fields(&problem), ["sort", "status", "verdict"]);
}

/// A boundary search on leakage for `csd_acceptance` over the b737 mission: a bracket no
/// wider than the tolerance, and single runs just inside and just outside it pass and fail.
#[tokio::test]
async fn a_boundary_search_brackets_the_crossing_to_its_tolerance() {
    let app = TestApp::spawn(&["--workers", "2"]).await;
    let definition = json!({
        "name": "how worn may the pump get",
        "base": {"preset": "b737-mission"},
        "design": {"kind": "boundary", "parameter": "hydraulics.leakage_coefficient",
                   "range": [2e-11, 2e-10], "verdict": "csd_acceptance",
                   "tolerance": {"relative": 0.02}, "probes": 2},
        "keep_traces": "none",
    });
    let id = create(&*app, &definition).await;
    let study = wait_finished(&*app, &id).await;
    let point = &study["boundary"][0];
    assert_eq!(point["crossing"], true, "{study}");
    assert_eq!(point["monotone"], true);
    let (pass, fail) = (
        point["last_pass"].as_f64().unwrap(),
        point["first_fail"].as_f64().unwrap(),
    );
    assert!(pass < fail, "leakage passes below, fails above: {point}");
    assert!(
        fail - pass <= 0.02 * fail,
        "bracket within the tolerance: {point}"
    );
    assert_eq!(point["runs"], study["members_total"]);
    for (leakage, passes) in [(pass, true), (fail, false)] {
        let mut scenario = sim_preset("b737-mission");
        scenario["hydraulics"]["leakage_coefficient"] = leakage.into();
        let job = app.jobs().submit_scenario(scenario).await;
        let job = app.jobs().wait_finished(&job).await;
        let verdict = job["verdicts"]
            .as_array()
            .unwrap()
            .iter()
            .find(|v| v["name"] == "csd_acceptance")
            .unwrap();
        assert_eq!(verdict["passed"], passes, "at {leakage}");
    }

    // A range without a crossing says so.
    let mut none = definition.clone();
    none["design"]["range"] = json!([2e-12, 1e-11]);
    let id = create(&*app, &none).await;
    let study = wait_finished(&*app, &id).await;
    assert_eq!(study["boundary"][0]["crossing"], false, "{study}");
    assert!(
        study["boundary"][0]["summary"]
            .as_str()
            .unwrap()
            .contains("no crossing")
    );
}

fn sim_preset(name: &str) -> Value {
    let preset = sim_core::preset(name).unwrap();
    serde_json::to_value(preset.scenario).unwrap()
}

#[tokio::test]
async fn a_cancelled_study_runs_no_more_members() {
    let app = TestApp::spawn(&["--workers", "1"]).await;
    let definition = json!({
        "name": "long",
        "base": {"scenario": {"duration_s": 1.0}},
        "parameters": [{"path": "controller.pid.kp", "range": [1e-6, 4e-6], "steps": 50}],
        "design": {"kind": "grid"},
        "keep_traces": "none",
    });
    let id = create(&*app, &definition).await;
    let deadline = Instant::now() + STUDY_TIMEOUT;
    while app.get(&format!("/api/v1/studies/{id}")).await.expect(200)["counts"]["succeeded"] == 0 {
        assert!(Instant::now() < deadline);
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let cancelled = app
        .post_json(&format!("/api/v1/studies/{id}/cancel"), &json!({}))
        .await
        .expect(200);
    assert_eq!(cancelled["status"], "cancelled");
    let at_cancel = app.get(&format!("/api/v1/studies/{id}")).await.expect(200);
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let later = app.get(&format!("/api/v1/studies/{id}")).await.expect(200);
    assert_eq!(
        later["counts"], at_cancel["counts"],
        "nothing ran after the cancel"
    );
    assert_eq!(later["counts"]["running"], 0);
    assert_eq!(later["counts"]["queued"], 0);
    app.post_json(&format!("/api/v1/studies/{id}/cancel"), &json!({}))
        .await
        .expect_problem(409);
    // A job submitted now runs: the pool is free.
    let job = app.jobs().submit_scenario(json!({"duration_s": 0.2})).await;
    assert_eq!(app.jobs().wait_finished(&job).await["status"], "succeeded");
}
