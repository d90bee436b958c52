//! `csdlab run` and `csdlab presets`.

use serde_json::Value;

use crate::harness::csdlab;

#[test]
fn invalid_input_exits_2_lists_every_field_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        (
            r#"{"duration_s": -1, "hydraulics": {"leakage_coefficient": -1}}"#,
            vec!["duration_s: ", "hydraulics.leakage_coefficient: "],
        ),
        (
            r#"{"hydraulics": {"leakage": 1}}"#,
            vec!["hydraulics.leakage: unknown field"],
        ),
        (r#"{"duration_s": "#, vec!["scenario.json: malformed JSON"]),
    ];
    for (text, expected) in cases {
        std::fs::write(dir.path().join("scenario.json"), text).unwrap();
        let output = csdlab(["run", "scenario.json", "--csv", "trace.csv"], dir.path());
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(2), "{text}: {stderr}");
        for line in expected {
            assert!(
                stderr.lines().any(|l| l.starts_with(line)),
                "{line:?} not in {stderr}"
            );
        }
        assert!(output.stdout.is_empty());
        assert!(
            !dir.path().join("trace.csv").exists(),
            "no CSV for invalid input"
        );
    }
    let missing = csdlab(["run", "missing.json"], dir.path());
    assert_eq!(missing.status.code(), Some(2));
    let unknown_preset = csdlab(["run", "--preset", "nope"], dir.path());
    assert_eq!(unknown_preset.status.code(), Some(2));
}

#[test]
fn presets_run_with_their_own_analysis_and_piped_output_is_only_the_result() {
    let dir = tempfile::tempdir().unwrap();
    let presets = csdlab(["presets"], dir.path());
    assert!(presets.status.success());
    let presets: Value = serde_json::from_slice(&presets.stdout).unwrap();
    assert!(presets.as_array().unwrap().len() >= 7);

    let run = csdlab(
        ["run", "--preset", "load-steps", "--csv", "steps.csv"],
        dir.path(),
    );
    assert!(run.status.success());
    assert!(run.stderr.is_empty(), "no progress bar when piped");
    let result: Value = serde_json::from_slice(&run.stdout).unwrap();
    assert_eq!(result["analysis"], "transient");
    assert_eq!(result["scenario"]["duration_s"], 20.0);
    assert!(result["metrics"]["frequency_min_hz"].is_number());
    let csv = std::fs::read_to_string(dir.path().join("steps.csv")).unwrap();
    assert_eq!(csv.lines().count(), 20_002);

    let characteristic = csdlab(["run", "--preset", "characteristic-table1"], dir.path());
    assert!(characteristic.status.success());
    let result: Value = serde_json::from_slice(&characteristic.stdout).unwrap();
    assert_eq!(result["analysis"], "characteristic");
    assert!(
        !result["characteristic"]["curves"]
            .as_array()
            .unwrap()
            .is_empty()
    );
}

/// `csdlab study`: a 3 × 4 grid over leakage and kp gives 12 members, and each member's
/// metrics and verdicts are those of `csdlab run` of the same scenario, to the bit (the CSV
/// writes each number as the shortest text that reads back to the same f64).
#[test]
fn a_study_grid_gives_every_member_the_results_of_its_own_run() {
    let dir = tempfile::tempdir().unwrap();
    let base = serde_json::json!({"duration_s": 2.0, "engine": {"n2_rpm": [[0.0, 11000.0]]}});
    let study = serde_json::json!({
        "name": "wear × gains",
        "base": {"scenario": base},
        "parameters": [
            {"path": "hydraulics.leakage_coefficient", "range": [2e-12, 8e-12], "steps": 3},
            {"path": "controller.pid.kp", "values": [1e-6, 2e-6, 3e-6, 4e-6]},
        ],
        "design": {"kind": "grid"},
    });
    std::fs::write(dir.path().join("study.json"), study.to_string()).unwrap();
    let output = csdlab(
        [
            "study",
            "study.json",
            "--table",
            "members.csv",
            "--workers",
            "2",
        ],
        dir.path(),
    );
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let summary: Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(summary["members_total"], 12);
    assert_eq!(summary["counts"]["succeeded"], 12);

    let mut table = csv::Reader::from_path(dir.path().join("members.csv")).unwrap();
    let header: Vec<String> = table.headers().unwrap().iter().map(String::from).collect();
    assert_eq!(
        header[..4],
        [
            "index",
            "hydraulics.leakage_coefficient",
            "controller.pid.kp",
            "status"
        ]
    );
    assert!(header.contains(&"csd_acceptance_passed".to_string()));
    let rows: Vec<csv::StringRecord> = table.records().map(Result::unwrap).collect();
    assert_eq!(rows.len(), 12);
    let leakages = [2e-12, 5e-12, 8e-12];
    let kps = [1e-6, 2e-6, 3e-6, 4e-6];
    for (i, row) in rows.iter().enumerate() {
        let (leakage, kp) = (leakages[i / 4], kps[i % 4]);
        assert_eq!(row[1].parse::<f64>().unwrap(), leakage, "row {i}");
        assert_eq!(row[2].parse::<f64>().unwrap(), kp, "row {i}");
        let mut single = base.clone();
        single["hydraulics"] = serde_json::json!({"leakage_coefficient": leakage});
        single["controller"] = serde_json::json!({"pid": {"kp": kp}});
        std::fs::write(dir.path().join("single.json"), single.to_string()).unwrap();
        let run = csdlab(["run", "single.json"], dir.path());
        assert!(run.status.success());
        let run: Value = serde_json::from_slice(&run.stdout).unwrap();
        for (column, name) in header.iter().enumerate().skip(4) {
            if let Some(verdict) = name.strip_suffix("_passed") {
                let v = run["verdicts"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .find(|v| v["name"] == verdict)
                    .unwrap();
                assert_eq!(row[column], v["passed"].to_string(), "row {i} {name}");
            } else if let Some(verdict) = name.strip_suffix("_margin") {
                let v = run["verdicts"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .find(|v| v["name"] == verdict)
                    .unwrap();
                assert_eq!(
                    row[column].parse::<f64>().ok(),
                    v["worst_margin"].as_f64(),
                    "row {i} {name}"
                );
            } else {
                // `accuracy.step_s` and `accuracy.estimated_error_hz` are the run's accuracy.
                let metric = match name.strip_prefix("accuracy.") {
                    Some(field) => &run["accuracy"][field],
                    None => name.split('.').fold(&run["metrics"], |v, key| &v[key]),
                };
                assert_eq!(
                    row[column].parse::<f64>().unwrap(),
                    metric.as_f64().unwrap(),
                    "row {i} {name}"
                );
            }
        }
    }
}

#[test]
fn an_invalid_study_exits_2_naming_each_member_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let study = serde_json::json!({
        "name": "bad",
        "base": {"preset": "test-stand"},
        "parameters": [
            {"path": "hydraulics.leakage_coefficient", "values": [2e-12, -1.0]},
            {"path": "controller.pid.kq", "values": [1e-6]},
        ],
        "design": {"kind": "grid"},
    });
    std::fs::write(dir.path().join("study.json"), study.to_string()).unwrap();
    let output = csdlab(
        ["study", "study.json", "--table", "members.csv"],
        dir.path(),
    );
    assert_eq!(output.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("parameters[1].path: controller.pid has no field \"kq\""),
        "{stderr}"
    );
    assert!(!dir.path().join("members.csv").exists());
    // With the path fixed, the member that does not validate is named with its field.
    let mut fixed = study.clone();
    fixed["parameters"][1]["path"] = "controller.pid.kp".into();
    std::fs::write(dir.path().join("study.json"), fixed.to_string()).unwrap();
    let output = csdlab(["study", "study.json"], dir.path());
    assert_eq!(output.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr
            .lines()
            .any(|l| l.starts_with("members[1].hydraulics.leakage_coefficient: ")),
        "{stderr}"
    );
}
