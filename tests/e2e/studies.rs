//! Studies on the real server: members equal single jobs, invalid definitions stored
//! never, members paged, sorted and tabled, a boundary found to its tolerance.

use std::time::Duration;

use serde_json::{Value, json};

use crate::fixtures::{error_fields, id_of};
use crate::harness::{Api, TestApp};

async fn create(api: &Api, definition: &Value) -> String {
    let answer = api.post_json("/api/v1/studies", definition).await;
    let location = answer.header("location").to_string();
    let study = answer.expect(202);
    assert_eq!(location, format!("/api/v1/studies/{}", id_of(&study)));
    id_of(&study)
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
    let id = create(&app, &grid()).await;
    let study = app.studies().wait_finished(&id).await;
    assert_eq!(study["status"], "succeeded");
    assert_eq!(study["members_total"], 12);
    assert_eq!(study["counts"]["succeeded"], 12);
    assert_eq!(study["progress"], 1.0);
    let members = all_members(&app, &id, "").await;
    assert_eq!(members.len(), 12);
    // The verdicts the API lists are the ones each member was judged by, with their units.
    let listed = app.get("/api/v1/verdicts").await.expect(200);
    let listed: Vec<(Value, Value)> = listed
        .as_array()
        .unwrap()
        .iter()
        .map(|v| (v["name"].clone(), v["margin_unit"].clone()))
        .collect();
    let judged: Vec<(Value, Value)> = members[0]["verdicts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| (v["name"].clone(), v["margin_unit"].clone()))
        .collect();
    assert_eq!(listed, judged);
    assert_eq!(listed.len(), 3);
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
            // The member's accuracy is the job's (`accuracy.step_s`, …), its metrics the
            // job's metrics.
            let expected = match name.strip_prefix("accuracy.") {
                Some(field) => &single["accuracy"][field],
                None => name.split('.').fold(metrics, |v, key| &v[key]),
            };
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
    // The 19 metrics, the accuracy's step and estimate, and 2 columns a verdict.
    assert_eq!(header.len(), 4 + 19 + 2 + 2 * 3);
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
async fn a_studys_tolerance_reaches_every_member_and_each_reports_its_accuracy() {
    let app = TestApp::spawn(&["--workers", "2"]).await;
    // A base asking for 1e-5 Hz: every member runs at the step it chooses (1e-4/3 s),
    // within it, and the study's extremes name the least accurate member.
    let definition = json!({
        "name": "fine tolerance",
        "base": {"scenario": {"duration_s": 0.5, "solver": {"tolerance_hz": 1e-5}}},
        "parameters": [
            {"path": "hydraulics.leakage_coefficient", "values": [2e-12, 6e-12]},
            {"path": "controller.pid.kp", "values": [1e-6, 3e-6]},
        ],
        "design": {"kind": "grid"},
        "keep_traces": "all",
    });
    let id = create(&app, &definition).await;
    let study = app.studies().wait_finished(&id).await;
    assert_eq!(study["counts"]["succeeded"], 4, "{study}");
    let members = all_members(&app, &id, "").await;
    let mut worst = (0.0, -1);
    for member in &members {
        let metrics = &member["metrics"];
        let step = metrics["accuracy.step_s"].as_f64().unwrap();
        let estimate = metrics["accuracy.estimated_error_hz"].as_f64().unwrap();
        assert!((step - 1e-4 / 3.0).abs() < 1e-18, "{member}");
        assert!(estimate > 0.0 && estimate <= 1e-5, "{member}");
        if estimate > worst.0 {
            worst = (estimate, member["index"].as_i64().unwrap());
        }
        // The member's kept job ran its scenario with the base's tolerance.
        let job = app
            .get(&format!(
                "/api/v1/jobs/{}",
                member["job_id"].as_str().unwrap()
            ))
            .await
            .expect(200);
        assert_eq!(job["scenario"]["solver"]["tolerance_hz"], 1e-5, "{job}");
        assert_eq!(job["accuracy"]["estimated_error_hz"], estimate);
    }
    let extreme = &study["extremes"]["accuracy.estimated_error_hz"]["max"];
    assert_eq!(extreme["value"], worst.0, "{study}");
    assert_eq!(extreme["member"], worst.1, "{study}");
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
    // The study's whole cost is bounded: 12 members of 1 s at the chosen 1e-4 s, each
    // with its accuracy companion at 5e-5 s, are 3.6e5 steps.
    let costly = TestApp::spawn(&["--max-queued-steps", "300000"]).await;
    let problem = costly
        .post_json("/api/v1/studies", &grid())
        .await
        .expect_problem(422);
    assert_eq!(error_fields(&problem), ["design"], "{problem}");
    assert!(
        problem.to_string().contains("3.600e5 simulation steps"),
        "{problem}"
    );
    let listed = app.get("/api/v1/studies").await.expect(200);
    assert_eq!(listed["items"], json!([]), "nothing stored");
}

#[tokio::test]
async fn members_sort_by_any_metric_and_filter_by_status_and_verdict() {
    let app = TestApp::spawn(&["--workers", "2"]).await;
    let mut definition = grid();
    definition["keep_traces"] = "none".into();
    let id = create(&app, &definition).await;
    app.studies().wait_finished(&id).await;
    let by_index = all_members(&app, &id, "").await;
    assert!(
        by_index.iter().all(|m| m["job_id"].is_null()),
        "keep_traces none"
    );
    for (query, key, descending) in [
        ("sort=peak_pressure_mpa", "peak_pressure_mpa", false),
        ("sort=-energy.leakage_kj", "energy.leakage_kj", true),
        ("sort=csd_acceptance_margin", "csd_acceptance_margin", false),
    ] {
        let sorted = all_members(&app, &id, query).await;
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
    assert_eq!(all_members(&app, &id, "status=succeeded").await.len(), 12);
    assert_eq!(all_members(&app, &id, "status=queued").await.len(), 0);
    let passed = all_members(&app, &id, "verdict=csd_acceptance").await.len();
    let failed = all_members(&app, &id, "verdict=!csd_acceptance")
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
    let id = create(&app, &definition).await;
    let study = app.studies().wait_finished(&id).await;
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
    let id = create(&app, &none).await;
    let study = app.studies().wait_finished(&id).await;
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
    // 400 s of simulated time: seconds on one worker even with the ensemble's lanes.
    let definition = json!({
        "name": "long",
        "base": {"scenario": {"duration_s": 2.0}},
        "parameters": [{"path": "controller.pid.kp", "range": [1e-6, 4e-6], "steps": 200}],
        "design": {"kind": "grid"},
        "keep_traces": "none",
    });
    let id = create(&app, &definition).await;
    app.studies().wait_succeeded(&id, 1).await;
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

/// kill -9 mid-study, restart: every member finishes exactly once, and members that had
/// finished before the kill did not run again (their attempts stay 1).
#[tokio::test]
async fn a_study_killed_mid_run_finishes_every_member_exactly_once() {
    let mut server = crate::harness::TestServer::start(&["--workers", "2"]).await;
    let definition = json!({
        "name": "interrupted",
        // 4 s at the chosen 1e-4 s with the accuracy's companion: 1.2e5 steps a member,
        // long enough for the kill to come mid-study.
        "base": {"scenario": {"duration_s": 4.0}},
        "parameters": [{"path": "controller.pid.kp", "range": [1e-6, 4e-6], "steps": 24}],
        "design": {"kind": "grid"},
        "keep_traces": "all",
    });
    let id = create(&server, &definition).await;
    let study = server.studies().wait_succeeded(&id, 4).await;
    server.kill();
    let done = study["counts"]["succeeded"].as_u64().unwrap();
    assert!(done < 24, "the kill comes mid-study: {study}");
    // What had finished is read from the file while no server runs.
    server.restart().await;
    let before: Vec<Value> = all_members(&server, &id, "status=succeeded").await;
    let study = server.studies().wait_finished(&id).await;
    assert_eq!(study["counts"]["succeeded"], 24, "{study}");
    let members = all_members(&server, &id, "").await;
    for member in &before {
        let now = &members[member["index"].as_u64().unwrap() as usize];
        assert_eq!(
            now["attempts"], 1,
            "finished before the kill, never run again: {now}"
        );
        assert_eq!(now["metrics"], member["metrics"]);
        assert_eq!(now["job_id"], member["job_id"]);
    }
    // Exactly one result each: one kept job per member, and no other.
    let jobs: std::collections::HashSet<&str> = members
        .iter()
        .map(|m| m["job_id"].as_str().expect("kept"))
        .collect();
    assert_eq!(jobs.len(), 24);
    let (rows,): (i64,) = server
        .db
        .connect()
        .await
        .fetch_one("SELECT count(*) FROM jobs WHERE study_id = $1", &[&id])
        .await
        .unwrap();
    assert_eq!(rows, 24, "one member job each in the database");
}

/// A single job submitted while a long study runs starts within about one batch's run
/// time (the ensemble kernel's lane count of members, run side by side): the workers take
/// queued jobs before members.
#[tokio::test]
async fn a_job_submitted_during_a_study_starts_after_at_most_one_batch() {
    let app = TestApp::spawn(&["--workers", "1"]).await;
    let definition = json!({
        "name": "long",
        "base": {"scenario": {"duration_s": 2.0}},
        "parameters": [{"path": "controller.pid.kp", "range": [1e-6, 4e-6], "steps": 200}],
        "design": {"kind": "grid"},
        "keep_traces": "none",
    });
    let id = create(&app, &definition).await;
    app.studies().wait_succeeded(&id, 1).await;
    let job = app.jobs().submit_scenario(json!({"duration_s": 0.2})).await;
    let job = app.jobs().wait_finished(&job).await;
    let study = app.get(&format!("/api/v1/studies/{id}")).await.expect(200);
    let finished = study["counts"]["succeeded"].as_u64().unwrap();
    assert!(
        finished < 200,
        "the job did not wait for the study: {study}"
    );
    // The job waited for the batch running when it came, and no other: between its
    // submission and its start at most two batches finished (the one running, and one
    // that may have been started in the instant before the job was queued). A member's
    // duration is its batch's over the batch's members.
    let members = all_members(&app, &id, "status=succeeded").await;
    let longest = members
        .iter()
        .map(|m| m["duration_s"].as_f64().unwrap())
        .fold(0.0, f64::max);
    let batch = sim_core::sim::lanes_for(sim_core::sim::Kernel::detect()) as f64;
    let waited = seconds_between(&job["created_at"], &job["started_at"]);
    assert!(
        waited <= 2.0 * batch * longest + 0.5,
        "waited {waited} s; a batch of {batch} takes {} s",
        batch * longest
    );
    app.post_json(&format!("/api/v1/studies/{id}/cancel"), &json!({}))
        .await
        .expect(200);
}

fn seconds_between(from: &Value, to: &Value) -> f64 {
    let seconds = |t: &Value| {
        // RFC 3339 with milliseconds, UTC: HH:MM:SS.mmm of the same day is enough here.
        let t = t.as_str().unwrap();
        let time = &t[11..t.len() - 1];
        let parts: Vec<f64> = time.split(':').map(|p| p.parse().unwrap()).collect();
        parts[0] * 3600.0 + parts[1] * 60.0 + parts[2]
    };
    seconds(to) - seconds(from)
}

/// `csdlab study` and the server give identical members and results for one definition.
#[tokio::test]
async fn the_command_line_and_the_server_give_the_same_members_and_results() {
    let app = TestApp::spawn(&["--workers", "2"]).await;
    let definition = json!({
        "name": "lhs",
        "base": {"scenario": {"duration_s": 1.0}},
        "parameters": [
            {"path": "hydraulics.leakage_coefficient",
             "distribution": {"kind": "lognormal", "median": 4e-12, "sigma": 0.3}},
            {"path": "controller.pid.kp", "range": [1e-6, 4e-6]},
        ],
        "design": {"kind": "lhs", "samples": 8, "seed": 42},
        "keep_traces": "none",
    });
    let id = create(&app, &definition).await;
    app.studies().wait_finished(&id).await;
    let served = app
        .get(&format!("/api/v1/studies/{id}/members.csv"))
        .await
        .text();
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("study.json"), definition.to_string()).unwrap();
    let output = crate::harness::csdlab(
        ["study", "study.json", "--table", "members.csv"],
        dir.path(),
    );
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let local = std::fs::read_to_string(dir.path().join("members.csv")).unwrap();
    assert_eq!(served, local);
}

/// The study's SSE stream: its state now, a `progress` event as members finish, and a
/// final `status` event, after which the stream ends.
#[tokio::test]
async fn a_study_streams_its_progress_and_ends_with_its_status() {
    let app = TestApp::spawn(&["--workers", "2"]).await;
    let mut definition = grid();
    definition["keep_traces"] = "none".into();
    let id = create(&app, &definition).await;
    let mut events = app
        .event_stream(&format!("/api/v1/studies/{id}/events"))
        .await;
    let mut seen = Vec::new();
    while let Some((name, data)) = events.next().await {
        seen.push((name, data));
    }
    let (last_name, last) = seen.last().expect("events");
    assert_eq!(last_name, "status");
    assert_eq!(last["status"], "succeeded");
    assert_eq!(last["counts"]["succeeded"], 12);
    let done: Vec<u64> = seen
        .iter()
        .map(|(_, e)| e["counts"]["succeeded"].as_u64().unwrap())
        .collect();
    assert!(
        done.windows(2).all(|w| w[0] <= w[1]),
        "counts only grow: {done:?}"
    );
    assert!(seen.len() >= 3, "progress on the way: {seen:?}");
    assert!(
        seen[..seen.len() - 1]
            .iter()
            .all(|(name, _)| name == "progress")
    );
    app.get("/api/v1/studies/nope/events")
        .await
        .expect_problem(404);
}

/// A study definition saved in the archive beside scenarios: named, versioned, listed
/// apart, checked like a study to run (nothing stored if it fails), exported and imported;
/// a study run from it records the version it ran.
#[tokio::test]
async fn a_saved_study_is_versioned_in_the_archive_and_a_study_records_the_version_it_ran() {
    let app = TestApp::spawn(&["--workers", "2"]).await;
    let definition = |steps: u32| {
        json!({
            "base": {"scenario": {"duration_s": 0.3}},
            "parameters": [{"path": "controller.pid.kp", "range": [1e-6, 4e-6], "steps": steps}],
            "design": {"kind": "grid"},
            "keep_traces": "none",
        })
    };
    let saved = app
        .archive()
        .create(&json!({"name": "kp sweep", "tags": ["gains"], "study": definition(3)}))
        .await
        .expect(201);
    let id = id_of(&saved);
    assert_eq!(
        (saved["kind"].as_str(), saved["version"].as_i64()),
        (Some("study"), Some(1))
    );
    assert!(
        saved.get("scenario").is_none(),
        "a saved study has no scenario: {saved}"
    );
    assert_eq!(saved["study"]["parameters"][0]["steps"], 3);
    assert_eq!(saved["study"]["keep_traces"], "none");

    // Checked as a study is, members included; nothing stored when it fails.
    let bad = json!({
        "name": "bad sweep",
        "study": {
            "base": {"scenario": {"duration_s": 0.3}},
            "parameters": [
                {"path": "hydraulics.no_such_field", "values": [1.0]},
                {"path": "controller.pid.kp", "values": [-1.0]},
            ],
            "design": {"kind": "grid"},
        },
    });
    let problem = app.archive().create(&bad).await.expect_problem(422);
    let fields = error_fields(&problem);
    assert!(
        fields.iter().any(|f| f.starts_with("parameters[0]")),
        "the unknown path is named: {problem}"
    );
    let named = json!({"name": "named", "study": {"name": "x", "design": {"kind": "grid"}}});
    let problem = app.archive().create(&named).await.expect_problem(422);
    assert!(
        error_fields(&problem).contains(&"name".to_string()),
        "{problem}"
    );

    // Listed as studies, not as scenarios.
    let studies = app.get("/api/v1/scenarios?kind=study").await.expect(200);
    let names: Vec<&str> = studies["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["kp sweep"]);
    let scenarios = app.get("/api/v1/scenarios").await.expect(200);
    assert_eq!(
        scenarios["items"].as_array().unwrap().len(),
        0,
        "{scenarios}"
    );

    // A new version; a scenario document is not one.
    let second = app
        .archive()
        .put(
            &id,
            &json!({"name": "kp sweep", "tags": ["gains"], "study": definition(4)}),
        )
        .await
        .expect(201);
    assert_eq!(second["version"], 2);
    let wrong = json!({"name": "kp sweep", "scenario": {"duration_s": 1.0}});
    let problem = app.archive().put(&id, &wrong).await.expect_problem(422);
    assert_eq!(error_fields(&problem), ["study"], "{problem}");
    let diff = app.archive().diff(&id, 1, 2).await.expect(200);
    // Lists differ whole, as a scenario's profiles do.
    assert_eq!(diff["changes"][0]["path"], "parameters", "{diff}");
    assert_eq!(diff["changes"][0]["b"][0]["steps"], 4, "{diff}");

    // Run version 1, then the latest: each study says which version it ran.
    let first = create(&app, &json!({"saved": {"id": id, "version": 1}})).await;
    let latest = create(&app, &json!({"saved": {"id": id}, "name": "latest gains"})).await;
    let first = app.studies().wait_finished(&first).await;
    let latest = app.studies().wait_finished(&latest).await;
    assert_eq!(first["saved"], json!({"id": id, "version": 1}));
    assert_eq!(
        (first["name"].as_str(), first["members_total"].as_u64()),
        (Some("kp sweep"), Some(3))
    );
    assert_eq!(latest["saved"], json!({"id": id, "version": 2}));
    assert_eq!(
        (latest["name"].as_str(), latest["members_total"].as_u64()),
        (Some("latest gains"), Some(4))
    );
    assert_eq!(latest["counts"]["succeeded"], 4);

    // A saved study is no scenario to run as a job, nor a scenario a saved study.
    let problem = app
        .post_json("/api/v1/jobs", &json!({"scenario_id": id}))
        .await
        .expect_problem(422);
    assert_eq!(error_fields(&problem), ["scenario_id"], "{problem}");
    let scenario = app
        .archive()
        .create(&json!({"name": "plain", "scenario": {"duration_s": 0.3}}))
        .await
        .expect(201);
    let problem = app
        .post_json(
            "/api/v1/studies",
            &json!({"saved": {"id": id_of(&scenario)}}),
        )
        .await
        .expect_problem(422);
    assert_eq!(error_fields(&problem), ["saved.id"], "{problem}");
    let problem = app
        .post_json(
            "/api/v1/studies",
            &json!({"saved": {"id": id, "version": 9}}),
        )
        .await
        .expect_problem(422);
    assert_eq!(error_fields(&problem), ["saved.version"], "{problem}");

    // Exported with its history and imported under another name, still a study.
    let file = app.archive().export(&id).await.expect(200);
    assert_eq!(file["kind"], "study");
    assert_eq!(file["versions"][1]["study"]["parameters"][0]["steps"], 4);
    let imported = app
        .archive()
        .import(&file, Some("kp sweep, imported"))
        .await
        .expect(201);
    assert_eq!(
        (imported["kind"].as_str(), imported["version"].as_i64()),
        (Some("study"), Some(2))
    );
    assert_eq!(imported["study"], second["study"]);
}
