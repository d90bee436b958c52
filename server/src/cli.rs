//! `csdlab run`, `csdlab presets` and `csdlab study`.

use std::io::{IsTerminal, Write};
use std::path::Path;
use std::process::ExitCode;

use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;
use sim_core::{Analysis, FieldError, Flow, ValidScenario};

use crate::config::{RecordingArgs, RunArgs, StudyArgs};
use crate::run::{self, Results};
use crate::studies::definition::StudyDefinition;
use crate::studies::local::{self, LocalStudy};
use crate::studies::results;
use crate::traces::{self, Block, Selection, TraceBlock};

/// Exit status for input the run cannot accept.
const EXIT_INVALID_INPUT: u8 = 2;
/// Exit status for a run that started but failed (unstable, panicked, I/O).
const EXIT_RUN_FAILED: u8 = 1;

pub fn presets() -> ExitCode {
    print_json(&serde_json::to_value(sim_core::presets()).expect("presets serialise"));
    ExitCode::SUCCESS
}

pub fn run(args: RunArgs) -> ExitCode {
    let (scenario, analysis) = match resolve(&args) {
        Ok(resolved) => resolved,
        Err(errors) => {
            for error in errors {
                eprintln!("{error}");
            }
            return ExitCode::from(EXIT_INVALID_INPUT);
        }
    };
    let bar = std::io::stderr().is_terminal().then(progress_bar);
    let result = run::execute(&scenario, analysis, |fraction| {
        if let Some(bar) = &bar {
            bar.set_position((fraction * 1000.0) as u64);
        }
        Flow::Continue
    });
    if let Some(bar) = &bar {
        bar.finish_and_clear();
    }
    let report = match result {
        Ok(report) => report,
        Err(error) => {
            eprintln!("error: {error}");
            return ExitCode::from(EXIT_RUN_FAILED);
        }
    };
    let scenario = serde_json::to_value(scenario.scenario()).expect("a scenario serialises");
    let output = match report {
        Results::Transient { outcome, trace, .. } => {
            if let Some(path) = &args.csv
                && let Err(error) = write_csv(path, trace)
            {
                eprintln!("{}: {error}", path.display());
                return ExitCode::from(EXIT_RUN_FAILED);
            }
            json!({
                "scenario": scenario,
                "analysis": analysis,
                "metrics": outcome.metrics,
                "verdicts": outcome.verdicts,
                "disturbances": outcome.disturbances,
                "accuracy": outcome.accuracy,
            })
        }
        Results::Characteristic(characteristic) => json!({
            "scenario": scenario,
            "analysis": analysis,
            "characteristic": characteristic,
        }),
    };
    print_json(&output);
    ExitCode::SUCCESS
}

/// The validated scenario and the analysis to run, or every problem with the input.
fn resolve(args: &RunArgs) -> Result<(ValidScenario, Analysis), Vec<FieldError>> {
    let problem = |field: &str, message: String| vec![FieldError::new(field, message)];
    if let Some(name) = &args.preset {
        let preset = sim_core::preset(name).ok_or_else(|| {
            let known: Vec<&str> = sim_core::presets().iter().map(|p| p.name).collect();
            problem(
                "preset",
                format!("unknown preset {name:?}; known: {}", known.join(", ")),
            )
        })?;
        let analysis = args.analysis.map_or(preset.analysis, Analysis::from);
        let mut value = serde_json::to_value(&preset.scenario).expect("a preset serialises");
        with_recordings(&mut value, &args.recordings)?;
        return Ok((crate::input::scenario(value)?, analysis));
    }
    let path = args
        .scenario
        .as_deref()
        .expect("clap requires a scenario or --preset");
    let name = path.display().to_string();
    let text = std::fs::read(path).map_err(|e| problem(&name, e.to_string()))?;
    let mut value = crate::input::parse_json(&text)
        .map_err(|e| problem(&name, format!("malformed JSON: {e}")))?;
    if !value.is_object() {
        return Err(problem(&name, "must be a scenario object".into()));
    }
    with_recordings(&mut value, &args.recordings)?;
    let analysis = args.analysis.map_or(Analysis::Transient, Analysis::from);
    Ok((crate::input::scenario(value)?, analysis))
}

/// `--n2-csv` and `--load-csv` put into `document` (a scenario object): each file's text
/// and name into the recording at its profile, options the document gives there kept.
fn with_recordings(
    document: &mut serde_json::Value,
    args: &RecordingArgs,
) -> Result<(), Vec<FieldError>> {
    let files = [
        ("engine", "n2_rpm", &args.n2_csv, "--n2-csv"),
        ("load", "power_kw", &args.load_csv, "--load-csv"),
    ];
    for (section, field, file, flag) in files {
        let Some(path) = file else { continue };
        let text = std::fs::read_to_string(path)
            .map_err(|e| vec![FieldError::new(flag, format!("{}: {e}", path.display()))])?;
        let name = path.file_name().map_or_else(
            || path.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        );
        let object = document.as_object_mut().expect("a scenario object");
        let section = object
            .entry(section)
            .or_insert_with(|| json!({}))
            .as_object_mut()
            .ok_or_else(|| vec![FieldError::new(section, "must be an object")])?;
        let spec = section.entry(field).or_insert_with(|| json!({}));
        if !spec.is_object() {
            *spec = json!({});
        }
        let spec = spec.as_object_mut().expect("an object");
        spec.insert("csv".into(), json!(text));
        spec.insert("name".into(), json!(name));
    }
    Ok(())
}

pub fn study(args: StudyArgs) -> ExitCode {
    let name = args.study.display().to_string();
    let plan = std::fs::read(&args.study)
        .map_err(|e| vec![FieldError::new(&name, e.to_string())])
        .and_then(|text| {
            crate::input::parse_json(&text)
                .map_err(|e| vec![FieldError::new(&name, format!("malformed JSON: {e}"))])
        })
        .and_then(|mut value| {
            if args.recordings.n2_csv.is_some() || args.recordings.load_csv.is_some() {
                let base = value
                    .pointer_mut("/base/scenario")
                    .filter(|base| base.is_object())
                    .ok_or_else(|| {
                        vec![FieldError::new(
                            "base.scenario",
                            "--n2-csv and --load-csv need a base scenario document",
                        )]
                    })?;
                with_recordings(base, &args.recordings)?;
            }
            Ok(value)
        })
        .and_then(|value| {
            crate::input::from_value::<StudyDefinition>(value).map_err(|error| vec![error])
        })
        .and_then(StudyDefinition::check);
    let plan = match plan {
        Ok(plan) => plan,
        Err(errors) => {
            errors.iter().for_each(|error| eprintln!("{error}"));
            return ExitCode::from(EXIT_INVALID_INPUT);
        }
    };
    let workers = args
        .workers
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let bar = std::io::stderr().is_terminal().then(|| {
        let bar = ProgressBar::new(0);
        bar.set_style(
            ProgressStyle::with_template(
                "{bar:40} {pos}/{len} members {elapsed_precise} eta {eta}",
            )
            .expect("a valid template"),
        );
        bar
    });
    let progress = |done: usize, total: usize| {
        if let Some(bar) = &bar {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
        }
    };
    let study = match local::run_study(&plan, workers, args.max_study_members, &progress) {
        Ok(study) => study,
        Err(errors) => {
            errors.iter().for_each(|error| eprintln!("{error}"));
            return ExitCode::from(EXIT_INVALID_INPUT);
        }
    };
    if let Some(bar) = &bar {
        bar.finish_and_clear();
    }
    if let Some(path) = &args.table
        && let Err(error) = write_table(path, &study)
    {
        eprintln!("{}: {error}", path.display());
        return ExitCode::from(EXIT_RUN_FAILED);
    }
    print_json(&serde_json::to_value(&study.summary).expect("a summary serialises"));
    ExitCode::SUCCESS
}

/// The members table, as `GET /api/v1/studies/{id}/members.csv` serves it.
fn write_table(path: &Path, study: &LocalStudy) -> Result<(), csv::Error> {
    let mut table = csv::Writer::from_path(path)?;
    table.write_record(results::table_header(&study.columns))?;
    for f in &study.members {
        let status = match f.result {
            results::MemberResult::Succeeded { .. } => "succeeded",
            results::MemberResult::Failed { .. } => "failed",
        };
        table.write_record(results::table_row(
            f.member.index,
            &f.member.values,
            status,
            Some(&f.result),
        ))?;
    }
    table.flush()?;
    Ok(())
}

fn progress_bar() -> ProgressBar {
    let bar = ProgressBar::new(1000);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {percent:>3}% {elapsed_precise} eta {eta}")
            .expect("a valid template"),
    );
    bar
}

/// Writes the whole trace with the same header and number format as `/trace.csv`.
fn write_csv(path: &Path, trace: Vec<TraceBlock>) -> std::io::Result<()> {
    let all = Selection::everything();
    let mut file = std::io::BufWriter::new(std::fs::File::create(path)?);
    let mut text = String::new();
    traces::csv::header(&all, &mut text);
    for block in trace {
        let block = Block::from(block);
        block.csv_rows(&all, 0..block.samples(), &mut text);
        file.write_all(text.as_bytes())?;
        text.clear();
    }
    file.flush()
}

/// Prints the result; a closed stdout (`| head`) is the reader's choice, not an error.
fn print_json(value: &serde_json::Value) {
    let mut stdout = std::io::stdout().lock();
    let _ = serde_json::to_writer_pretty(&mut stdout, value)
        .map_err(std::io::Error::from)
        .and_then(|()| writeln!(stdout));
}
