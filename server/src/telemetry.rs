//! Logging set-up and the in-process counters behind `/metrics`.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::IsTerminal;
use std::sync::Mutex;

/// Logs go to stderr (stdout carries the CLI's results and the listening line).
pub fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_ansi(std::io::stderr().is_terminal())
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

/// Upper bounds of the duration histograms, s.
const BUCKETS_S: [f64; 12] = [
    0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 60.0,
];

#[derive(Debug, Default, Clone)]
struct Histogram {
    counts: [u64; BUCKETS_S.len()],
    count: u64,
    sum: f64,
}

impl Histogram {
    fn observe(&mut self, value: f64) {
        for (count, bound) in self.counts.iter_mut().zip(BUCKETS_S) {
            if value <= bound {
                *count += 1;
            }
        }
        self.count += 1;
        self.sum += value;
    }

    fn render(&self, name: &str, help: &str, out: &mut String) {
        let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} histogram");
        for (count, bound) in self.counts.iter().zip(BUCKETS_S) {
            let _ = writeln!(out, "{name}_bucket{{le=\"{bound}\"}} {count}");
        }
        let _ = writeln!(out, "{name}_bucket{{le=\"+Inf\"}} {}", self.count);
        let _ = writeln!(out, "{name}_sum {}\n{name}_count {}", self.sum, self.count);
    }
}

#[derive(Debug, Default)]
struct Counters {
    /// (method, status) → requests.
    http_requests: BTreeMap<(String, u16), u64>,
    run_seconds: Histogram,
    store_seconds: Histogram,
}

/// Counters the server keeps in memory; the job counts come from the database.
#[derive(Debug, Default)]
pub struct Telemetry {
    counters: Mutex<Counters>,
}

impl Telemetry {
    fn counters(&self) -> std::sync::MutexGuard<'_, Counters> {
        self.counters
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    pub fn count_request(&self, method: &str, status: u16) {
        *self
            .counters()
            .http_requests
            .entry((method.to_string(), status))
            .or_default() += 1;
    }

    pub fn observe_run(&self, seconds: f64) {
        self.counters().run_seconds.observe(seconds);
    }

    pub fn observe_store(&self, seconds: f64) {
        self.counters().store_seconds.observe(seconds);
    }

    /// The Prometheus text exposition of these counters.
    pub fn render(&self, out: &mut String) {
        let counters = self.counters();
        let _ = writeln!(
            out,
            "# HELP csdlab_http_requests_total HTTP requests answered.\n\
             # TYPE csdlab_http_requests_total counter"
        );
        for ((method, status), count) in &counters.http_requests {
            let _ = writeln!(
                out,
                "csdlab_http_requests_total{{method=\"{method}\",status=\"{status}\"}} {count}"
            );
        }
        counters.run_seconds.render(
            "csdlab_job_run_seconds",
            "Wall time of simulation runs.",
            out,
        );
        counters.store_seconds.render(
            "csdlab_result_store_seconds",
            "Time to write a run's results and trace.",
            out,
        );
    }
}

/// The message a panic was raised with.
pub fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic without a message".to_string())
}
