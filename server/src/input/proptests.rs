//! Property tests of the path a scenario body takes into the server (the JSON text
//! through [`parse_json`], then `POST /api/v1/jobs`' [`SubmitJob::parse`] and admission,
//! or `PUT /api/v1/scenarios/{id}`'s [`ScenarioBody::parse`]), on generated documents
//! ([`super::mutations`]): it never panics, and it ends in either a valid scenario that
//! reads back as itself or field errors, each with a message and a dotted path.
//!
//! `PROPTEST_CASES` sets the cases of the first test (10,000 by default, a few seconds in
//! release); the `#[ignore]`d soak runs 100,000 (figures in RELIABILITY.md).

use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};
use serde_json::{Value, json};
use sim_core::FieldError;

use super::mutations::document;
use super::{from_value, parse_json, scenario, stored};
use crate::archive::model::ScenarioBody;
use crate::jobs::admission::Limits;
use crate::jobs::model::{JobSource, SubmitJob};
use crate::jobs::store::QueueCaps;

/// Cases of the CI run unless `PROPTEST_CASES` says otherwise.
const CI_CASES: u32 = 10_000;
const SOAK_CASES: u32 = 100_000;

/// The limits of a server with the default flags.
fn default_limits() -> Limits {
    let cli = <crate::config::Cli as clap::Parser>::try_parse_from(["csdlab", "serve"])
        .expect("the default flags parse");
    let Some(crate::config::Command::Serve(config)) = cli.command else {
        panic!("csdlab serve parses");
    };
    Limits {
        queue: QueueCaps {
            jobs: config.queue_cap,
            steps: config.max_queued_steps,
        },
        max_steps_per_run: config.max_steps_per_run,
        max_trace_samples: config.max_trace_samples,
        max_characteristic_s: config.max_characteristic_s,
    }
}

/// A field path as the server writes them: `a.b[2].c`, `[0]` (a document sent as an
/// array), or empty for the document itself.
fn well_formed_path(field: &str) -> bool {
    let index = |rest: &str| -> Option<usize> {
        let (digits, _) = rest.strip_prefix('[')?.split_once(']')?;
        digits.parse::<usize>().ok().map(|_| digits.len() + 2)
    };
    let mut rest = field;
    let mut first = true;
    while !rest.is_empty() {
        if let Some(len) = index(rest) {
            rest = &rest[len..];
        } else {
            if !first {
                let Some(after) = rest.strip_prefix('.') else {
                    return false;
                };
                rest = after;
            }
            let len = rest
                .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
                .unwrap_or(rest.len());
            if len == 0 {
                return false;
            }
            rest = &rest[len..];
        }
        first = false;
    }
    true
}

/// Errors as the contract has them: at least one, each with a message and a well-formed
/// path.
fn check_errors(errors: &[FieldError]) -> Result<(), TestCaseError> {
    prop_assert!(!errors.is_empty(), "a refusal names at least one field");
    for error in errors {
        prop_assert!(!error.message.is_empty(), "{error:?}");
        prop_assert!(well_formed_path(&error.field), "{error:?}");
    }
    Ok(())
}

/// A valid scenario's stored document reads back as the same scenario.
fn check_round_trip(valid: &sim_core::ValidScenario) -> Result<(), TestCaseError> {
    let text = stored(valid);
    let again = scenario(parse_json(text.as_bytes()).expect("stored JSON parses"));
    prop_assert_eq!(again.as_ref().map(|v| v.scenario()), Ok(valid.scenario()));
    Ok(())
}

/// One generated document through both write paths.
/// Returns whether the job was admitted.
fn check(document: Value, limits: &Limits) -> Result<bool, TestCaseError> {
    // As the client sends it: JSON text.
    let text = json!({ "scenario": document, "label": "fuzz" }).to_string();
    let body = parse_json(text.as_bytes()).expect("serde_json's own text parses");
    let mut admitted = false;
    match from_value::<SubmitJob>(body)
        .map_err(|e| vec![e])
        .and_then(SubmitJob::parse)
    {
        Ok(request) => {
            let JobSource::Document(valid) = request.source else {
                return Err(TestCaseError::fail("a document became an archived source"));
            };
            check_round_trip(&valid)?;
            match limits.admit(&valid, request.analysis.into()) {
                Ok(steps) => {
                    prop_assert!(steps > 0);
                    admitted = true;
                }
                Err(errors) => check_errors(&errors)?,
            }
        }
        Err(errors) => check_errors(&errors)?,
    }

    let body = ScenarioBody {
        name: Some("fuzz".into()),
        description: None,
        tags: None,
        scenario: Some(document.clone()),
        study: None,
    };
    match body.parse("tester", None) {
        Ok(_) => prop_assert!(scenario(document.clone()).is_ok()),
        Err(errors) => check_errors(&errors)?,
    }
    Ok(admitted)
}

fn run(cases: u32) {
    let limits = default_limits();
    let started = std::time::Instant::now();
    let mut runner = TestRunner::new(Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    });
    let admitted = std::sync::atomic::AtomicU32::new(0);
    runner
        .run(&document(), |document| {
            let ok = check(document, &limits)?;
            admitted.fetch_add(u32::from(ok), std::sync::atomic::Ordering::Relaxed);
            Ok(())
        })
        .unwrap_or_else(|error| panic!("{error}"));
    let admitted = admitted.into_inner();
    eprintln!(
        "{cases} generated scenario documents in {:.1} s: {admitted} admitted, {} refused",
        started.elapsed().as_secs_f64(),
        cases - admitted
    );
    // Both ends are reached: the generator neither breaks every document nor none.
    assert!(
        admitted > 0 && admitted < cases,
        "{admitted} of {cases} admitted"
    );
}

#[test]
fn generated_documents_end_valid_or_in_field_errors_never_in_a_panic() {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|n| n.parse().ok())
        .unwrap_or(CI_CASES);
    run(cases);
}

#[test]
#[ignore = "the soak: 100,000 cases; figures in RELIABILITY.md"]
fn soak_100_000_generated_documents() {
    run(SOAK_CASES);
}

#[test]
fn the_path_check_takes_the_servers_paths_and_refuses_others() {
    for good in [
        "",
        "duration_s",
        "engine.n2_rpm[2]",
        "a[0][1].b",
        "[0]",
        "[3].kp",
    ] {
        assert!(well_formed_path(good), "{good}");
    }
    for bad in [".", "a..b", "a.", "a[x]", "a[1", "a b", "a.[0]x"] {
        assert!(!well_formed_path(bad), "{bad}");
    }
}
