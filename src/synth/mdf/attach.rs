//! Attaching the filters to a bundle: one MDF per design case, from the case plants.

use super::{
    synthesize_mdfs, synthesize_mdfs_noise_aware, MdfError, MdfMethod, MdfOptions, MdfSynthesis,
    NoiseAwareChoice,
};
use crate::lti::{Continuous, StateSpace};

/// Synthesises one MDF per design case of `bundle` (from the case plants, in case order) and puts
/// [`MdfDesign::filter`](super::MdfDesign::filter) of each into `cases[i].mdf` as a discrete system. Returns the synthesis
/// for reporting (orders, gap matrix). The bundle is not validated here.
pub fn attach_mdfs(
    bundle: &mut crate::bundle::Bundle,
    opts: &MdfOptions,
) -> Result<MdfSynthesis, MdfError> {
    attach_mdfs_with(bundle, opts, &MdfMethod::Exact).map(|(syn, _)| syn)
}

/// [`attach_mdfs`] with the design chosen by `method`: the exact design ([`synthesize_mdfs`]) or the
/// noise-aware one ([`synthesize_mdfs_noise_aware`], whose per-filter choices come back too; empty
/// for the exact design).
pub fn attach_mdfs_with(
    bundle: &mut crate::bundle::Bundle,
    opts: &MdfOptions,
    method: &MdfMethod,
) -> Result<(MdfSynthesis, Vec<NoiseAwareChoice>), MdfError> {
    let models = case_models(bundle)?;
    let (syn, choices) = match method {
        MdfMethod::Exact => (synthesize_mdfs(&models, opts)?, Vec::new()),
        MdfMethod::NoiseAware(na) => synthesize_mdfs_noise_aware(&models, opts, na)?,
    };
    for (case, d) in bundle.cases.iter_mut().zip(&syn.designs) {
        case.mdf = Some(crate::bundle::System::Discrete(d.filter.clone()));
    }
    Ok((syn, choices))
}

/// The continuous case plants of a bundle, in case order.
pub fn case_models(
    bundle: &crate::bundle::Bundle,
) -> Result<Vec<StateSpace<Continuous>>, MdfError> {
    bundle
        .cases
        .iter()
        .enumerate()
        .map(|(i, c)| {
            c.plant
                .require_continuous("the plant")
                .cloned()
                .map_err(|reason| MdfError::Signals { model: i, reason })
        })
        .collect()
}
