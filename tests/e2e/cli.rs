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
