//! The limits the verdicts judge against, read from `limits.json`, which cites the
//! source and the confidence of every number (MODEL.md §8).

use std::sync::OnceLock;

use serde::Deserialize;

/// A number with its citation. The citation is not read at run time; it is in the type so
/// that a `limits.json` with a number that cites no source does not load.
#[derive(Debug, Clone, Deserialize)]
pub struct Cited {
    pub value: f64,
    #[allow(dead_code, reason = "required by the format, not read at run time")]
    pub source: String,
    #[allow(dead_code, reason = "required by the format, not read at run time")]
    pub confidence: String,
}

#[derive(Debug, Clone, Deserialize)]
pub struct CsdAcceptance {
    pub description: String,
    pub speed_tolerance_pct: Cited,
    pub settle_allowance_s: Cited,
}

#[derive(Debug, Clone, Deserialize)]
pub struct SteadyState {
    pub description: String,
    pub low_hz: Cited,
    pub high_hz: Cited,
    pub window_s: Cited,
}

#[derive(Debug, Clone, Deserialize)]
pub struct EnvelopeStep {
    pub until_s: f64,
    pub deviation_hz: f64,
    #[allow(dead_code, reason = "required by the format, not read at run time")]
    pub source: String,
    #[allow(dead_code, reason = "required by the format, not read at run time")]
    pub confidence: String,
}

#[derive(Debug, Clone, Deserialize)]
pub struct Transient {
    pub description: String,
    pub envelope: Vec<EnvelopeStep>,
    pub after_low_hz: Cited,
    pub after_high_hz: Cited,
}

#[derive(Debug, Clone, Deserialize)]
pub struct Limits {
    pub csd_acceptance: CsdAcceptance,
    pub mil_std_704f_steady_state: SteadyState,
    pub mil_std_704_transient: Transient,
    pub nominal_hz: Cited,
}

/// The limits shipped with sim-core.
pub fn limits() -> &'static Limits {
    static LIMITS: OnceLock<Limits> = OnceLock::new();
    LIMITS.get_or_init(|| {
        serde_json::from_str(include_str!("../limits.json"))
            .expect("sim-core/limits.json is well-formed (checked by a test)")
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_number_cites_its_source() {
        let l = limits();
        let cited = [
            &l.csd_acceptance.speed_tolerance_pct,
            &l.csd_acceptance.settle_allowance_s,
            &l.mil_std_704f_steady_state.low_hz,
            &l.mil_std_704f_steady_state.high_hz,
            &l.mil_std_704f_steady_state.window_s,
            &l.mil_std_704_transient.after_low_hz,
            &l.mil_std_704_transient.after_high_hz,
            &l.nominal_hz,
        ];
        for c in cited {
            assert!(!c.source.is_empty() && !c.confidence.is_empty());
        }
        assert_eq!(l.mil_std_704_transient.envelope.len(), 3);
        assert!(
            l.mil_std_704_transient
                .envelope
                .iter()
                .all(|e| !e.source.is_empty() && !e.confidence.is_empty())
        );
        assert_eq!(l.mil_std_704f_steady_state.low_hz.value, 393.0);
    }
}
