//! Prometheus histograms of the reasoning worker (issue 15 item 2): wall seconds of each
//! scene (`stage="total"`) and the per-stage seconds MoPR reports in its diagnostics
//! (thread-seconds for the parallel stages; [`crate::results::StageTiming`]).

use std::collections::BTreeMap;
use std::sync::Mutex;

use super::metrics::{write_histogram, Histogram};
use crate::results::PoseResults;

/// Upper bounds of the reasoning-time buckets, seconds (`+Inf` is implied).
pub const REASONING_BUCKETS_S: [f64; 11] =
    [0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 120.0];
/// Stage label of the whole scene.
pub const TOTAL_STAGE: &str = "total";

#[derive(Debug, Default, Clone)]
struct Counts {
    buckets: [u64; REASONING_BUCKETS_S.len()],
    count: u64,
    sum: f64,
}

impl Counts {
    fn observe(&mut self, s: f64) {
        for (n, le) in self.buckets.iter_mut().zip(REASONING_BUCKETS_S) {
            if s <= le {
                *n += 1;
            }
        }
        self.count += 1;
        self.sum += s;
    }
}

/// Histograms by stage.
#[derive(Debug, Default)]
pub struct ReasoningMetrics {
    by_stage: Mutex<BTreeMap<String, Counts>>,
}

impl ReasoningMetrics {
    /// Records one scene: its wall time and its stages.
    pub fn observe(&self, results: &PoseResults, wall_s: f64) {
        let mut m = self.by_stage.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        m.entry(TOTAL_STAGE.to_string()).or_default().observe(wall_s);
        for st in results.diagnostics.iter().flat_map(|d| &d.stages) {
            m.entry(st.stage.clone()).or_default().observe(st.seconds);
        }
    }

    /// Scenes observed for `stage`.
    pub fn count(&self, stage: &str) -> u64 {
        let m = self.by_stage.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        m.get(stage).map_or(0, |h| h.count)
    }

    /// The exposition of `glint_reasoning_seconds`.
    pub fn render(&self) -> String {
        let m = self.by_stage.lock().unwrap_or_else(std::sync::PoisonError::into_inner).clone();
        let mut o = String::new();
        o.push_str("# HELP glint_reasoning_seconds Reasoning time per scene and MoPR stage.\n");
        o.push_str("# TYPE glint_reasoning_seconds histogram\n");
        for (stage, h) in &m {
            let series = Histogram {
                bounds: &REASONING_BUCKETS_S,
                buckets: &h.buckets,
                sum: h.sum,
                count: h.count,
            };
            write_histogram(
                &mut o,
                "glint_reasoning_seconds",
                &format!("stage=\"{stage}\""),
                &series,
            );
        }
        o
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::results::{ReasoningDiagnostics, StageTiming};

    #[test]
    fn histograms_count_scenes_per_stage() {
        let m = ReasoningMetrics::default();
        let mut r = PoseResults::new(Vec::new());
        r.diagnostics = Some(ReasoningDiagnostics {
            stages: vec![StageTiming { stage: "icp".into(), seconds: 0.3 }],
            ..Default::default()
        });
        m.observe(&r, 2.0);
        m.observe(&r, 0.07);
        assert_eq!(m.count(TOTAL_STAGE), 2);
        assert_eq!(m.count("icp"), 2);
        let text = m.render();
        assert!(
            text.contains("glint_reasoning_seconds_bucket{stage=\"total\",le=\"0.1\"} 1"),
            "{text}"
        );
        assert!(text.contains("glint_reasoning_seconds_bucket{stage=\"total\",le=\"2.5\"} 2"));
        assert!(text.contains("glint_reasoning_seconds_count{stage=\"icp\"} 2"));
    }
}
