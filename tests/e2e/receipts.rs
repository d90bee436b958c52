//! Reproducibility receipts, `verify`, and a study member re-run with its trace, on the
//! real server: the trace hash is checked against one computed here from the served
//! trace, a verify that must differ does, and a re-run gives a twin's kept trace.

use serde_json::{Value, json};
use sha2::{Digest, Sha256};

use crate::fixtures::{CHANNEL_NAMES, id_of};
use crate::harness::{Api, TestApp};

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn is_sha256(value: &Value) -> bool {
    value.as_str().is_some_and(|s| {
        s.len() == 64
            && s.bytes()
                .all(|b| b.is_ascii_hexdigit() && !b.is_ascii_uppercase())
    })
}

/// Every field of a receipt present and well formed.
fn assert_well_formed(receipt: &Value) {
    assert_eq!(
        receipt["csdlab_version"],
        env!("CARGO_PKG_VERSION"),
        "{receipt}"
    );
    let commit = receipt["commit"].as_str().expect("a commit");
    assert!(
        commit == "unknown"
            || (commit.len() == 40 && commit.bytes().all(|b| b.is_ascii_hexdigit())),
        "{receipt}"
    );
    assert!(
        ["fused", "portable"].contains(&receipt["kernel"].as_str().unwrap_or("")),
        "{receipt}"
    );
    assert_eq!(receipt["model_version"], 2, "{receipt}");
    assert!(is_sha256(&receipt["scenario_sha256"]), "{receipt}");
    assert!(is_sha256(&receipt["trace_sha256"]), "{receipt}");
}

/// The SHA-256 of a served trace by the receipt's definition: row after row, each row's
/// 19 channels as little-endian f64 (parsed from the JSON exactly: float_roundtrip).
async fn trace_sha256_of(api: &Api, job: &str) -> String {
    let body = api.jobs().trace(job, "").await.expect(200);
    assert_eq!(body["channels"].as_array().unwrap().len(), 19);
    let columns: Vec<Vec<f64>> = CHANNEL_NAMES
        .iter()
        .map(|name| {
            body["columns"][name]
                .as_array()
                .unwrap_or_else(|| panic!("column {name}"))
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect()
        })
        .collect();
    let points = columns[0].len();
    assert!(points > 10);
    let mut hasher = Sha256::new();
    for k in 0..points {
        for column in &columns {
            hasher.update(column[k].to_le_bytes());
        }
    }
    hex(hasher.finalize().as_slice())
}

async fn create_study(api: &Api, definition: &Value) -> String {
    id_of(
        &api.post_json("/api/v1/studies", definition)
            .await
            .expect(202),
    )
}

async fn members(api: &Api, id: &str) -> Vec<Value> {
    let page = api
        .get(&format!("/api/v1/studies/{id}/members?limit=100"))
        .await
        .expect(200);
    page["items"].as_array().unwrap().clone()
}

#[tokio::test]
async fn a_finished_job_verifies_identical_and_its_receipt_hashes_its_trace() {
    let app = TestApp::spawn(&["--workers", "1"]).await;
    let id = app.jobs().submit_scenario(json!({"duration_s": 0.5})).await;
    let job = app.jobs().wait_finished(&id).await;
    assert_eq!(job["status"], "succeeded");
    let receipt = &job["receipt"];
    assert_well_formed(receipt);
    assert_eq!(receipt["trace_sha256"], trace_sha256_of(&app, &id).await);

    let verified = app
        .post_json(&format!("/api/v1/jobs/{id}/verify"), &json!({}))
        .await
        .expect(200);
    assert_eq!(verified["identical"], true, "{verified}");
    assert_eq!(&verified["receipt"], receipt);
    assert_eq!(
        &verified["rerun"], receipt,
        "same build, same CPU, same bits"
    );
    assert_eq!(verified["metrics"]["differing"], json!([]));
    assert_eq!(verified["metrics"]["max_abs_difference"], 0.0);
    assert_eq!(verified["trace"]["identical"], true);
    assert_eq!(verified["trace"]["max_abs_difference"], 0.0);
    assert_eq!(verified["trace"]["by"], "samples");
    assert!(verified["trace"]["first_differing_time_s"].is_null());

    // Viewers may not spend a run; characteristics and unknown jobs are refused.
    let viewer = app.user("vera", "viewer").await;
    viewer
        .post_json(&format!("/api/v1/jobs/{id}/verify"), &json!({}))
        .await
        .expect_problem(403);
    let characteristic = app
        .jobs()
        .submit(&json!({"scenario": {}, "analysis": "characteristic"}))
        .await
        .expect(202);
    let characteristic = id_of(&characteristic);
    let done = app.jobs().wait_finished(&characteristic).await;
    assert_eq!(done["status"], "succeeded");
    assert!(done["receipt"]["trace_sha256"].is_null(), "{done}");
    assert!(is_sha256(&done["receipt"]["scenario_sha256"]));
    app.post_json(&format!("/api/v1/jobs/{characteristic}/verify"), &json!({}))
        .await
        .expect_problem(409);
    app.post_json("/api/v1/jobs/no-such-job/verify", &json!({}))
        .await
        .expect_problem(404);
}

#[tokio::test]
async fn a_job_whose_stored_scenario_was_changed_verifies_different() {
    let app = TestApp::spawn(&["--workers", "1"]).await;
    let id = app
        .jobs()
        .submit_scenario(json!({"duration_s": 0.5, "hydraulics": {"leakage_coefficient": 2e-12}}))
        .await;
    let job = app.jobs().wait_finished(&id).await;
    assert_eq!(job["status"], "succeeded");

    let mut db = app.db.connect().await;
    let edit = db.pick(
        "UPDATE jobs SET scenario = json_set(scenario, '$.hydraulics.leakage_coefficient', 8e-12) \
         WHERE id = $1",
        "UPDATE jobs SET scenario = \
         jsonb_set(scenario::jsonb, '{hydraulics,leakage_coefficient}', '8e-12')::text \
         WHERE id = $1",
    );
    assert_eq!(db.execute(edit, &[&id]).await.unwrap(), 1);

    let verified = app
        .post_json(&format!("/api/v1/jobs/{id}/verify"), &json!({}))
        .await
        .expect(200);
    assert_eq!(verified["identical"], false, "{verified}");
    assert_ne!(
        verified["rerun"]["scenario_sha256"],
        verified["receipt"]["scenario_sha256"]
    );
    assert_ne!(
        verified["rerun"]["trace_sha256"],
        verified["receipt"]["trace_sha256"]
    );
    assert!(verified["metrics"]["max_abs_difference"].as_f64().unwrap() > 0.0);
    assert!(
        !verified["metrics"]["differing"]
            .as_array()
            .unwrap()
            .is_empty()
    );
    assert_eq!(verified["trace"]["identical"], false);
    assert!(verified["trace"]["max_abs_difference"].as_f64().unwrap() > 0.0);
    let first = verified["trace"]["first_differing_time_s"]
        .as_f64()
        .unwrap();
    assert!((0.0..=0.5).contains(&first), "{verified}");
}

fn twin(keep_traces: &str) -> Value {
    json!({
        "name": format!("twin {keep_traces}"),
        "base": {"scenario": {"duration_s": 0.5}},
        "parameters": [
            {"path": "hydraulics.leakage_coefficient", "values": [2e-12, 6e-12]},
        ],
        "design": {"kind": "grid"},
        "keep_traces": keep_traces,
    })
}

#[tokio::test]
async fn a_member_has_its_single_jobs_receipt_and_reruns_with_its_trace() {
    let app = TestApp::spawn(&["--workers", "2"]).await;
    let none = create_study(&app, &twin("none")).await;
    let all = create_study(&app, &twin("all")).await;
    assert_eq!(
        app.studies().wait_finished(&none).await["status"],
        "succeeded"
    );
    assert_eq!(
        app.studies().wait_finished(&all).await["status"],
        "succeeded"
    );
    let unkept = members(&app, &none).await;
    let kept = members(&app, &all).await;
    assert_eq!(unkept.len(), 2);

    for (member, twin) in unkept.iter().zip(&kept) {
        assert_well_formed(&member["receipt"]);
        assert!(member["job_id"].is_null());
        // Kept or not, the trace hash is the same; a single job of the same resolved
        // scenario has the same receipt.
        assert_eq!(member["receipt"], twin["receipt"]);
        let leakage = member["parameters"]["hydraulics.leakage_coefficient"].clone();
        let single = app
            .jobs()
            .submit_scenario(
                json!({"duration_s": 0.5, "hydraulics": {"leakage_coefficient": leakage}}),
            )
            .await;
        let single = app.jobs().wait_finished(&single).await;
        assert_eq!(
            single["receipt"]["scenario_sha256"],
            member["receipt"]["scenario_sha256"]
        );
        assert_eq!(
            single["receipt"]["trace_sha256"],
            member["receipt"]["trace_sha256"]
        );
        let kept_job = twin["job_id"].as_str().unwrap();
        assert_eq!(
            member["receipt"]["trace_sha256"],
            trace_sha256_of(&app, kept_job).await
        );
    }
    assert_ne!(
        unkept[0]["receipt"]["trace_sha256"],
        unkept[1]["receipt"]["trace_sha256"]
    );

    let answer = app
        .post_json(
            &format!("/api/v1/studies/{none}/members/1/rerun"),
            &json!({}),
        )
        .await;
    let location = answer.header("location").to_string();
    let job = answer.expect(202);
    let job_id = id_of(&job);
    assert_eq!(location, format!("/api/v1/jobs/{job_id}"));
    assert_eq!(job["label"], "twin none · member 1 (re-run)");
    assert_eq!(job["rerun_of"], json!({"study_id": none, "member": 1}));
    let listed = app.jobs().list_all("", 100).await;
    assert!(
        listed.iter().any(|j| j["id"] == job_id.as_str()),
        "a re-run is listed"
    );
    let finished = app.jobs().wait_finished(&job_id).await;
    assert_eq!(finished["status"], "succeeded");
    assert_eq!(
        finished["receipt"]["trace_sha256"],
        unkept[1]["receipt"]["trace_sha256"]
    );
    let rerun_csv = app.jobs().trace_csv(&job_id, "").await.text();
    let twin_csv = app
        .jobs()
        .trace_csv(kept[1]["job_id"].as_str().unwrap(), "")
        .await
        .text();
    assert!(rerun_csv.lines().count() > 10);
    assert_eq!(rerun_csv, twin_csv);
    let now = members(&app, &none).await;
    assert_eq!(now[1]["job_id"], job_id.as_str());
    assert!(now[0]["job_id"].is_null());

    app.post_json(
        &format!("/api/v1/studies/{none}/members/7/rerun"),
        &json!({}),
    )
    .await
    .expect_problem(404);
    app.post_json(
        &format!("/api/v1/studies/{none}/members/x/rerun"),
        &json!({}),
    )
    .await
    .expect_problem(404);
    let viewer = app.user("vic", "viewer").await;
    viewer
        .post_json(
            &format!("/api/v1/studies/{none}/members/0/rerun"),
            &json!({}),
        )
        .await
        .expect_problem(403);

    // Deleting the study keeps the re-run job.
    assert_eq!(
        app.delete(&format!("/api/v1/studies/{none}"))
            .await
            .status(),
        204
    );
    assert_eq!(
        app.jobs().get(&job_id).await.expect(200)["status"],
        "succeeded"
    );
}

#[tokio::test]
async fn a_member_that_has_not_finished_is_not_rerun() {
    let app = TestApp::spawn(&["--workers", "1"]).await;
    let id = create_study(
        &app,
        &json!({
            "name": "long",
            "base": {"scenario": {"duration_s": 1.0}},
            "parameters": [{"path": "controller.pid.kp", "range": [1e-6, 4e-6], "steps": 20}],
            "design": {"kind": "grid"},
            "keep_traces": "none",
        }),
    )
    .await;
    app.post_json(&format!("/api/v1/studies/{id}/cancel"), &json!({}))
        .await
        .expect(200);
    let unfinished = members(&app, &id)
        .await
        .into_iter()
        .find(|m| !["succeeded", "failed"].contains(&m["status"].as_str().unwrap()))
        .expect("20 one-second members do not all finish before the cancel");
    app.post_json(
        &format!("/api/v1/studies/{id}/members/{}/rerun", unfinished["index"]),
        &json!({}),
    )
    .await
    .expect_problem(409);
}

/// A verification is held to the job time cap: a stored scenario edited to run for long
/// is stopped at the cap and says so, rather than running on.
#[tokio::test]
async fn a_verify_stops_at_the_job_time_cap() {
    let app = TestApp::spawn(&["--workers", "1", "--job-time-cap-s", "1"]).await;
    let id = app.jobs().submit_scenario(json!({"duration_s": 0.2})).await;
    assert_eq!(app.jobs().wait_finished(&id).await["status"], "succeeded");
    let mut db = app.db.connect().await;
    let edit = db.pick(
        "UPDATE jobs SET scenario = json_set(scenario, '$.duration_s', 1000) WHERE id = $1",
        "UPDATE jobs SET scenario = jsonb_set(scenario::jsonb, '{duration_s}', '1000')::text \
         WHERE id = $1",
    );
    assert_eq!(db.execute(edit, &[&id]).await.unwrap(), 1);
    let problem = app
        .post_json(&format!("/api/v1/jobs/{id}/verify"), &json!({}))
        .await
        .expect_problem(409);
    let detail = problem["detail"].as_str().unwrap();
    assert!(detail.contains("time cap of 1 s"), "{detail}");
}
