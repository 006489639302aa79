//! Real Schur decomposition `A = Q T Q^T`, eigenvalues, and the reordering of a Schur form: the
//! crate's one real Schur path (every caller in `lti` and above goes through [`RealSchur`] or
//! [`eigenvalues`]; nothing calls nalgebra's `Schur`).
//!
//! * [`RealSchur::new`]: Householder Hessenberg reduction (nalgebra) followed by the Francis
//!   implicit double-shift QR iteration of LAPACK `dlahqr` (Francis 1961; deflation test of Ahues &
//!   Kressner 2004; exceptional shifts every 10 iterations without deflation). nalgebra's own
//!   `Schur` is not used because it has no exceptional shifts and stalls on e.g. cyclic permutation
//!   matrices (and did on a 79-state plant).
//! * [`eigenvalues`]: the same iteration on the balanced matrix ([`balance`], Parlett–Reinsch by
//!   exact powers of 2, as LAPACK `dgeev`), without accumulating `Q`.
//!   The 2x2 blocks are put into the LAPACK standard form by `dlanv2` (Anderson et al., LAPACK
//!   Users' Guide, 3rd ed. 1999): equal diagonal entries and off-diagonal entries of opposite sign,
//!   so every 2x2 block carries one complex-conjugate pair and every real eigenvalue is a 1x1 block.
//! * [`swap_blocks`]: exchange of two adjacent diagonal blocks by an orthogonal similarity, LAPACK
//!   `dlaexc` (Bai & Demmel 1993, "On swapping diagonal blocks in real Schur form", Linear Algebra
//!   Appl. 186:73-95), with the weak stability test of `dlaexc` and the strong (backward-error) test
//!   of Bai & Demmel §4 / LAPACK `dtgex2`; an ill-conditioned swap is refused and leaves `Q`, `T`
//!   unchanged.
//! * [`reorder_schur`]: moves selected eigenvalues to the leading block, LAPACK `dtrsen`/`dtrexc`.

mod balance;
mod blocks;
mod form;
mod householder;
mod qr;
mod reorder;
#[cfg(test)]
mod test_support;

pub use balance::balance;
pub(crate) use blocks::block_size_at;
pub use blocks::eigenvalues_of_schur;
pub use form::{eigenvalues, RealSchur};
pub(crate) use householder::householder_reflectors;
pub(crate) use reorder::{move_block_up, small_sylvester};
pub use reorder::{reorder_schur, swap_blocks};

/// Test helpers shared with `bdschur` and `reduce` (their path `schur::tests` is kept).
#[cfg(test)]
pub(crate) mod tests {
    pub(crate) use super::test_support::{assert_same_spectrum, Rng};
}
