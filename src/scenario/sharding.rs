//! Sharding of the grid (`--shard K/N`): the `K/N` grammar and the round-robin split into shards.

use super::error::{parse_err, ScenarioError};
use super::grid::Scenario;
use std::fmt;

/// A slice `K/N` of the grid (`--shard K/N`, K in 1..=N).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// This shard, 1-based.
    pub k: usize,
    /// Number of shards.
    pub n: usize,
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.k, self.n)
    }
}

/// Parses `--shard K/N` (e.g. `2/8`); K must be in 1..=N.
pub fn parse_shard(s: &str) -> Result<Shard, ScenarioError> {
    let err = |r: &str| parse_err("--shard", s, r);
    let (k, n) = s
        .trim()
        .split_once('/')
        .ok_or_else(|| err("write K/N, e.g. 2/8"))?;
    let k: usize = k
        .trim()
        .parse()
        .map_err(|_| err("K must be a whole number"))?;
    let n: usize = n
        .trim()
        .parse()
        .map_err(|_| err("N must be a whole number"))?;
    check_shard(k, n).map_err(|e| match e {
        ScenarioError::Parse { reason, .. } => parse_err("--shard", s, reason),
        other => other,
    })?;
    Ok(Shard { k, n })
}

fn check_shard(k: usize, n: usize) -> Result<(), ScenarioError> {
    if n == 0 {
        return Err(parse_err(
            "--shard",
            &format!("{k}/{n}"),
            "N must be at least 1",
        ));
    }
    if !(1..=n).contains(&k) {
        return Err(parse_err(
            "--shard",
            &format!("{k}/{n}"),
            format!("K must be in 1..={n}"),
        ));
    }
    Ok(())
}

/// The scenarios of shard `k` of `n` (1-based): round-robin, scenario with position p in the grid
/// goes to shard `p % n + 1`; ids are kept. The union of all shards is the grid, each scenario exactly
/// once. A shard may be empty when n exceeds the number of scenarios.
pub fn shard(scenarios: &[Scenario], k: usize, n: usize) -> Result<Vec<Scenario>, ScenarioError> {
    check_shard(k, n)?;
    Ok(scenarios
        .iter()
        .enumerate()
        .filter(|(p, _)| p % n == k - 1)
        .map(|(_, s)| s.clone())
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::grid::expand;
    use crate::scenario::spec::tests::spec;

    #[test]
    fn shards_partition_the_grid() {
        let g = expand(&spec(), 50.0);
        for n in [1, 2, 3, 7, 31, 40] {
            let mut ids: Vec<usize> = Vec::new();
            for k in 1..=n {
                let sh = shard(&g, k, n).unwrap();
                assert!(sh.len() <= g.len().div_ceil(n));
                ids.extend(sh.iter().map(|s| s.id));
            }
            ids.sort();
            assert_eq!(ids, (0..g.len()).collect::<Vec<_>>(), "n = {n}");
        }
        assert_eq!(shard(&g, 2, 4).unwrap(), shard(&g, 2, 4).unwrap());
        assert!(shard(&g, 0, 4).is_err());
        assert!(shard(&g, 5, 4).is_err());
        assert_eq!(parse_shard("2/8").unwrap(), Shard { k: 2, n: 8 });
        assert_eq!(parse_shard("2/8").unwrap().to_string(), "2/8");
        for s in ["0/8", "9/8", "1/0", "2", "a/b", "-1/3"] {
            assert!(
                parse_shard(s).unwrap_err().to_string().contains("--shard"),
                "{s}"
            );
        }
    }
}
