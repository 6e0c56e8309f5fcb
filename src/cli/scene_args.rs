//! Options that shape the simulated totes, shared by `glint synth` and
//! `glint eval-hypotheses`: pile size and density, and the LC sensor model.

use glint::sim::depth_model::LcModel;
use glint::sim::drop::MAX_INSTANCES;
use glint::sim::scene::SceneParams;

/// Tote and sensor options (flattened into the commands that simulate totes).
#[derive(Debug, Clone, clap::Args)]
pub struct SceneArgs {
    /// Instances per drop, `N` or `MIN-MAX` (default: the simulator's 8-12).
    #[arg(long, value_parser = parse_instance_range)]
    pub instances: Option<InstanceRange>,
    /// Fraction of the tote's free half-size over which instances are spawned
    /// (default: the simulator's 0.4; smaller: denser, more occluded piles).
    #[arg(long)]
    pub spawn_fraction: Option<f64>,
    /// LC depth + segmenter model: `realistic` (wrong depth from reflections, bleeding,
    /// smoothing, highlight bias; more merged masks) or `holes` (depth only removed: the
    /// simulator before issue #12, byte-identical for the same seed).
    #[arg(long, default_value_t = LcModel::Realistic)]
    pub lc_model: LcModel,
}

impl SceneArgs {
    /// The scene parameters these options select (simulator defaults otherwise).
    ///
    /// # Errors
    /// A spawn fraction outside (0, 1].
    pub fn scene_params(&self) -> anyhow::Result<SceneParams> {
        let mut p = SceneParams::with_lc_model(self.lc_model);
        if let Some(r) = self.instances {
            p.drop.instance_count_min = r.min;
            p.drop.instance_count_max = r.max;
        }
        if let Some(f) = self.spawn_fraction {
            anyhow::ensure!(
                f.is_finite() && f > 0.0 && f <= 1.0,
                "--spawn-fraction {f}: expected a fraction in (0, 1]"
            );
            p.drop.spawn_region_fraction = f;
        }
        Ok(p)
    }
}

/// Range of instances per simulated drop (`DropParams::instance_count_min`/`max`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InstanceRange {
    /// Fewest instances (inclusive).
    pub min: usize,
    /// Most instances (inclusive).
    pub max: usize,
}

/// Parses `N` or `MIN-MAX` (1 ≤ MIN ≤ MAX ≤ [`MAX_INSTANCES`]) for `--instances`.
///
/// # Errors
/// A message naming what is wrong.
pub fn parse_instance_range(s: &str) -> Result<InstanceRange, String> {
    let num = |t: &str| t.trim().parse::<usize>().map_err(|e| format!("instance count {t:?}: {e}"));
    let (min, max) = match s.split_once('-') {
        Some((a, b)) => (num(a)?, num(b)?),
        None => {
            let n = num(s)?;
            (n, n)
        }
    };
    if min == 0 || min > max || max > MAX_INSTANCES {
        return Err(format!("instance range {s:?}: expected 1 <= MIN <= MAX <= {MAX_INSTANCES}"));
    }
    Ok(InstanceRange { min, max })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn instance_ranges_parse_and_bad_ones_are_rejected() {
        assert_eq!(parse_instance_range("25-30"), Ok(InstanceRange { min: 25, max: 30 }));
        assert_eq!(parse_instance_range("7"), Ok(InstanceRange { min: 7, max: 7 }));
        for bad in ["0-3", "5-4", "1-65", "x", "3-", ""] {
            assert!(parse_instance_range(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn options_select_the_scene_params() {
        let args = SceneArgs {
            instances: Some(InstanceRange { min: 20, max: 25 }),
            spawn_fraction: Some(0.2),
            lc_model: LcModel::Holes,
        };
        let p = args.scene_params().unwrap();
        assert_eq!((p.drop.instance_count_min, p.drop.instance_count_max), (20, 25));
        assert_eq!(p.drop.spawn_region_fraction, 0.2);
        assert_eq!(p.lc_model(), LcModel::Holes);
        let bad = SceneArgs { spawn_fraction: Some(1.5), ..args };
        assert!(bad.scene_params().is_err());
        let default = SceneArgs { instances: None, spawn_fraction: None, ..bad };
        let d = default.scene_params().unwrap();
        assert_eq!(d.drop.instance_count_min, SceneParams::default().drop.instance_count_min);
    }
}
