//! Delay analysis of x' = A x + Ad x(t − d(t)): the exact stability map in the delay
//! ([`exact`], constant delay), the chart that puts it beside every LMI criterion's certified
//! intervals ([`chart`]), and the request that asks for one ([`request`]).

pub mod chart;
pub mod exact;
pub mod request;

pub use chart::{ChartSpec, Coverage, DelayChart, ExactEntry, delay_chart, with_robust, without_robust};
pub use exact::{Crossing, CrossingDirection, ExactError, ExactMap, exact_map};
pub use request::{DelayRequest, DelayRequestDto, TauD};
