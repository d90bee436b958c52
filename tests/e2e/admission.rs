//! Admission by cost: a run's steps, its trace samples and a characteristic's simulated
//! time are capped (422 naming the field and the limit), the queue counts its jobs' steps
//! (429), and a job that took the server down three times fails instead of running again.

use serde_json::{Value, json};

use crate::fixtures::{error_fields, id_of, short_scenario};
use crate::harness::{Api, TestApp, TestServer};

/// A one-hour mission at the default 10 µs step (3.6e8 steps, the default cap), with a
/// trace sparse enough for the samples cap (360,001 samples).
fn one_hour_mission() -> Value {
    json!({ "duration_s": 3600, "solver": { "output_interval_s": 0.01 } })
}

/// Submits `body`, which must be refused with 422; returns the problem's errors as
/// (field, message) pairs.
async fn refused(api: &Api, body: Value) -> Vec<(String, String)> {
    let problem = api.jobs().submit(&body).await.expect_problem(422);
    let fields = error_fields(&problem);
    let messages = problem["errors"].as_array().unwrap().iter();
    fields
        .into_iter()
        .zip(messages.map(|e| e["message"].as_str().unwrap().to_string()))
        .collect()
}

/// Asserts that `errors` is exactly one problem at `field` whose message holds every one
/// of `words` (the limit and the value).
fn one_error_at(errors: &[(String, String)], field: &str, words: &[&str]) {
    assert_eq!(errors.len(), 1, "{errors:?}");
    assert_eq!(errors[0].0, field, "{errors:?}");
    for word in words {
        assert!(errors[0].1.contains(word), "{word:?} in {errors:?}");
    }
}

/// Cancels and deletes job `id`: admitted is all a test of admission needs.
async fn discard(api: &Api, id: &str) {
    api.jobs().cancel(id).await;
    let deleted = api.jobs().delete(id).await;
    assert_eq!(deleted.status(), 204, "{}", deleted.text());
}

#[tokio::test]
async fn by_default_a_run_that_would_hold_a_worker_for_hours_is_refused_naming_its_field() {
    let app = TestApp::spawn(&["--workers", "1"]).await;

    let fine_step = json!({ "scenario": { "duration_s": 3600, "solver": {
        "step_s": 1e-7, "output_interval_s": 0.01 } } });
    let errors = refused(&app, fine_step).await;
    one_error_at(
        &errors,
        "solver.step_s",
        &["108000000000 steps", "at most 1080000000 steps"],
    );

    let long_characteristic = json!({
        "scenario": { "characteristic": { "run_s": 1e6 } },
        "analysis": "characteristic",
    });
    let errors = refused(&app, long_characteristic).await;
    one_error_at(
        &errors,
        "characteristic.run_s",
        &["54000000 s", "at most 3600 s"],
    );
}

#[tokio::test]
async fn each_cap_is_a_flag_and_its_422_names_the_field_the_limit_and_the_value() {
    let app = TestApp::spawn(&[
        "--workers",
        "1",
        "--max-steps-per-run",
        "300000",
        "--max-trace-samples",
        "1001",
        "--max-characteristic-s",
        "10",
    ])
    .await;

    // 20 s at the chosen 0.1 ms: 2e5 steps, 4e5 more of the accuracy's companion at
    // 0.05 ms, and, at 1 ms, 20,001 samples.
    let errors = refused(&app, json!({ "scenario": short_scenario(20.0) })).await;
    let fields: Vec<&str> = errors.iter().map(|(field, _)| field.as_str()).collect();
    assert_eq!(
        fields,
        ["duration_s", "solver.output_interval_s"],
        "{errors:?}"
    );
    assert!(errors[0].1.contains("600000 steps"), "{errors:?}");
    assert!(errors[0].1.contains("at most 300000 steps"), "{errors:?}");
    assert!(errors[1].1.contains("20001 trace samples"), "{errors:?}");
    assert!(errors[1].1.contains("at most 1001"), "{errors:?}");

    // The preset characteristic simulates 6 speeds × 9 torques × 2 s = 108 s.
    let errors = refused(
        &app,
        json!({ "scenario": {}, "analysis": "characteristic" }),
    )
    .await;
    one_error_at(&errors, "characteristic.run_s", &["108 s", "at most 10 s"]);

    // At the caps exactly: 3e5 steps (1e5 and the companion's 2e5), 1001 samples.
    let at_the_caps = json!({ "scenario": { "duration_s": 10,
        "solver": { "output_interval_s": 0.01 } } });
    let id = id_of(&app.jobs().submit(&at_the_caps).await.expect(202));
    discard(&app, &id).await;
}

#[tokio::test]
async fn every_preset_and_a_one_hour_mission_are_admitted_by_default() {
    let app = TestApp::spawn(&["--workers", "1"]).await;
    let presets = app.get("/api/v1/presets").await.expect(200);
    let mut bodies: Vec<Value> = presets
        .as_array()
        .unwrap()
        .iter()
        .map(
            |p| json!({ "scenario": p["scenario"], "analysis": p["analysis"], "label": p["name"] }),
        )
        .collect();
    assert!(bodies.len() >= 7, "{presets}");
    bodies.push(json!({ "scenario": one_hour_mission(), "label": "one hour" }));
    for body in bodies {
        let job = app.jobs().submit(&body).await.expect(202);
        discard(&app, &id_of(&job)).await;
    }
}

#[tokio::test]
async fn the_queue_refuses_a_job_past_its_queued_steps_with_429_and_retry_after() {
    let app = TestApp::spawn(&["--workers", "1", "--max-queued-steps", "31000000"]).await;
    // The worker is busy with the hour (3.6e8 steps: an empty queue takes any job).
    let running = app.jobs().submit_scenario(one_hour_mission()).await;
    app.jobs()
        .wait_until(&running, "running", |job| job["status"] == "running")
        .await;
    // 100 s at a given 10 µs: 1e7 steps, and 2e7 of the accuracy's companion.
    let hundred_s = json!({ "scenario": { "duration_s": 100,
        "solver": { "step_s": 1e-5, "output_interval_s": 0.01 } } });
    let queued = id_of(&app.jobs().submit(&hundred_s).await.expect(202));

    // 3e7 steps queued and 3e7 more would pass 3.1e7.
    let refused = app.jobs().submit(&hundred_s).await;
    let retry: u64 = refused.header("retry-after").parse().unwrap();
    assert!(retry >= 1);
    let problem = refused.expect_problem(429);
    let detail = problem["detail"].as_str().unwrap();
    assert!(detail.contains("30000000 simulation steps"), "{detail}");

    // Steps, not jobs: a short one still fits (3e7 + 3e3).
    let short = app.jobs().submit_scenario(short_scenario(0.1)).await;
    for id in [&running, &queued, &short] {
        discard(&app, id).await;
    }
}

#[tokio::test]
async fn a_job_the_server_died_in_three_times_fails_and_is_not_run_again() {
    if crate::harness::sqlite_only(
        "a restarted node takes back no run at start on PostgreSQL (another node may hold \
         it); the rescue after the lease counts the crashes, as the job store's tests show",
    ) {
        return;
    }
    let mut server = TestServer::start(&["--workers", "1"]).await;
    let poison = server.jobs().submit_scenario(one_hour_mission()).await;
    let other = server.jobs().submit_scenario(short_scenario(0.1)).await;

    // A SIGTERM puts the run back in the queue and is no crash; three kill -9s during its
    // runs are.
    let running = |attempts: i64| {
        move |job: &Value| job["status"] == "running" && job["attempts"] == attempts
    };
    server
        .jobs()
        .wait_until(&poison, "running", running(1))
        .await;
    assert!(server.terminate().await.success());
    server.restart().await;
    for attempt in 2..=4 {
        server
            .jobs()
            .wait_until(&poison, "running again", running(attempt))
            .await;
        let queued = server.jobs().get(&other).await.expect(200);
        assert_eq!(queued["status"], "queued", "one worker, busy: {queued}");
        server.restart().await;
    }

    let job = server.jobs().get(&poison).await.expect(200);
    assert_eq!(job["status"], "failed", "{job}");
    assert_eq!(job["attempts"], 4, "{job}");
    let error = job["error"].as_str().unwrap();
    assert!(
        error.contains("3 times") && error.contains("not retried"),
        "{error}"
    );
    assert!(job["finished_at"].is_string(), "{job}");

    let other = server.jobs().wait_finished(&other).await;
    assert_eq!(other["status"], "succeeded", "{other}");
    assert_eq!(other["attempts"], 1, "{other}");
    let job = server.jobs().get(&poison).await.expect(200);
    assert_eq!(
        (&job["status"], &job["attempts"]),
        (&json!("failed"), &json!(4)),
        "not run again: {job}"
    );
}
