//! # ftsmc-studio
//!
//! A design studio for finite-time sliding-mode controllers (FTSMC) with a reduced-order
//! observer (ROO) for linear time-delay systems with matched and mismatched uncertainty,
//! after Tsai & Nguyen (see `../shared/SPEC.md` for the method with the paper's misprints
//! resolved).
//!
//! The paper's pipeline is visible in the module tree:
//!
//! | step | module | SPEC | paper |
//! |---|---|---|---|
//! | plant model, validation | [`plant`] | §0 | (1) |
//! | assumption checks | [`assumptions`] | §1 | A1–A5 |
//! | sliding surface σ = F y | [`surface`] | §2 | (2), (6)–(10) |
//! | reduced-order observer | [`observer`] | §3 | (12), (13), (17) |
//! | error bounds η | [`bounds`] | §4 | (18), (27) |
//! | controller gains | [`gains`] | §5 | (22), (23), (32), (33) |
//! | LMI certificates | [`lmi`] | §6, §7 | (17), (37) |
//! | orchestration, verdict | [`design`] | §9 | — |
//! | every LMI as a CVXPY / YALMIP script | [`export`] | §7 | (17), (37), (38) |
//! | closed-loop simulation | [`sim`] | §8 | — |
//! | Rerun recordings | [`record`] | §8 | — |
//! | `ftsmc-studio simulate`, `merge`, `slurm` | [`cli`] | §8 | — |
//! | shards of a batch and their merge | [`shard`] | §8 | — |
//! | the batch as a Slurm job array | [`slurm`] | §8 | — |
//! | HTTP API | [`api`] | — | — |
//! | the compute pool (one pinned worker per CPU) | [`pool`] | — | — |
//!
//! The math modules (everything above `sim`) import no axum, tokio or rerun.

pub mod json_int;
pub mod linalg;
pub mod matrix_text;

pub mod assumptions;
pub mod bounds;
pub mod delay;
pub mod design;
pub mod export;
pub mod gains;
pub mod lmi;
pub mod observer;
pub mod params;
pub mod plant;
pub mod request;
pub mod surface;
pub mod surfaces;

pub mod api;
pub mod cli;
pub mod examples;
pub mod pool;
pub mod record;
pub mod shard;
pub mod sim;
pub mod slurm;
pub mod store;

/// Pure-Rust BLAS/LAPACK entry points (Fortran ABI) that clarabel's SDP support links
/// against when the `openblas` feature is off.
#[cfg(not(feature = "openblas"))]
pub mod lapack;

#[cfg(feature = "openblas")]
extern crate openblas_src;
