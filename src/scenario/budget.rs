//! The memory estimate of a run, taken before anything is allocated, and the limit it is checked
//! against.

use super::error::ScenarioError;
use super::grid::Scenario;
use super::spec::SweepSpec;

/// Default memory limit for one run [bytes] (8 GiB); see [`check_memory`].
pub const DEFAULT_MEMORY_LIMIT_BYTES: u64 = 8 << 30;

/// The sizes that drive a run's memory use.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GridSize {
    /// Runs = scenarios x controller modes.
    pub n_runs: usize,
    /// States per run (plant + MDFs + evaluators + switching filters + controllers).
    pub states_per_run: usize,
    /// Time steps per run.
    pub n_steps: usize,
    /// Values stored per run and per step (e.g. 1 for precomputed gust samples, 0 if computed on the fly).
    pub per_run_step_values: usize,
    /// Runs whose time histories are kept.
    pub history_runs: usize,
    /// Columns per kept history.
    pub history_columns: usize,
}

/// Estimated peak memory of a run [bytes], in f64: three copies of every state vector (current,
/// next, scratch), 1 KiB per run for parameters, outputs and its result row, the per-step values and
/// the kept histories (time plus columns). Saturates instead of overflowing.
pub fn estimate_memory_bytes(g: &GridSize) -> u64 {
    let prod = |f: &[usize]| {
        f.iter()
            .fold(1u128, |acc, &x| acc.saturating_mul(x as u128))
    };
    let states = prod(&[g.n_runs, g.states_per_run, 3, 8]);
    let fixed = prod(&[g.n_runs, 1024]);
    let per_step = prod(&[g.n_runs, g.per_run_step_values, g.n_steps, 8]);
    let hist = prod(&[
        g.history_runs,
        g.n_steps,
        g.history_columns.saturating_add(1),
        8,
    ]);
    let total = states
        .saturating_add(fixed)
        .saturating_add(per_step)
        .saturating_add(hist);
    u64::try_from(total).unwrap_or(u64::MAX)
}

/// Refuses a grid whose [`estimate_memory_bytes`] exceeds `limit_bytes`; returns the estimate.
pub fn check_memory(g: &GridSize, limit_bytes: u64) -> Result<u64, ScenarioError> {
    let e = estimate_memory_bytes(g);
    if e > limit_bytes {
        return Err(ScenarioError::TooLarge {
            estimated_bytes: e,
            limit_bytes,
        });
    }
    Ok(e)
}

/// Refuses a grid too large for the memory budget before anything of it is made or checked
/// entry by entry: the expanded grid of every scenario (which a shard expands too, to hash it)
/// and, for this shard (1 of `shard_n`), the fixed share of every run in
/// [`estimate_memory_bytes`]. A lower bound of the full estimate that the plan checks once the
/// runs exist, so what passes here may still be refused there.
pub fn check_grid_size(spec: &SweepSpec, shard_n: usize) -> Result<(), ScenarioError> {
    let scenarios = spec.n_scenarios();
    let runs = scenarios
        .saturating_mul(spec.run_modes().len() as u128)
        .div_ceil(shard_n.max(1) as u128);
    let runs_bytes = estimate_memory_bytes(&GridSize {
        n_runs: usize::try_from(runs).unwrap_or(usize::MAX),
        ..GridSize::default()
    });
    let grid_bytes =
        u64::try_from(scenarios.saturating_mul(std::mem::size_of::<Scenario>() as u128))
            .unwrap_or(u64::MAX);
    let estimated_bytes = runs_bytes.saturating_add(grid_bytes);
    if estimated_bytes > DEFAULT_MEMORY_LIMIT_BYTES {
        return Err(ScenarioError::TooLarge {
            estimated_bytes,
            limit_bytes: DEFAULT_MEMORY_LIMIT_BYTES,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 4096 runs x 100 states x 3 copies x 8 B + 4096 KiB = 9830400 + 4194304 bytes (hand count).
    #[test]
    fn memory_estimate() {
        let g = GridSize {
            n_runs: 4096,
            states_per_run: 100,
            n_steps: 1000,
            ..Default::default()
        };
        assert_eq!(estimate_memory_bytes(&g), 4096 * 100 * 24 + 4096 * 1024);
        let h = GridSize {
            history_runs: 2,
            history_columns: 9,
            ..g
        };
        assert_eq!(
            estimate_memory_bytes(&h) - estimate_memory_bytes(&g),
            2 * 1000 * 10 * 8
        );
        let huge = GridSize {
            n_runs: usize::MAX,
            states_per_run: usize::MAX,
            ..g
        };
        assert_eq!(estimate_memory_bytes(&huge), u64::MAX);
        assert!(check_memory(&g, DEFAULT_MEMORY_LIMIT_BYTES).is_ok());
        let e = check_memory(
            &GridSize {
                n_runs: 1 << 30,
                states_per_run: 200,
                ..g
            },
            DEFAULT_MEMORY_LIMIT_BYTES,
        );
        assert!(e.unwrap_err().to_string().contains("too large for memory"));
    }
}
