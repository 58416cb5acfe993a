//! What a [`BayesOpt`](super::BayesOpt) tells its observers.

#[cfg(doc)]
use super::BayesOpt;
use crate::gp::RepairStats;
use crate::kernel::ClippedEstimates;

/// Where the point returned by [`BayesOpt::ask`] came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum AskSource {
    /// A point of the initial design
    /// ([`BayesOptConfig::with_initial_design`](crate::bo::BayesOptConfig::with_initial_design)),
    /// while fewer than its points are held as observations.
    Initial,
    /// The best acquisition value DIRECT found among the candidates that are not duplicates of an
    /// evaluated point (DIRECT sees duplicates as infeasible).
    Direct,
    /// Every candidate DIRECT evaluated was a duplicate of an evaluated point, so the point is a uniform
    /// draw in the box (drawn again while it is a duplicate) from the generator passed to `ask`.
    AllDuplicates,
    /// The candidates DIRECT evaluated, duplicates aside, were at least two and all had the same
    /// acquisition value, so DIRECT's choice among them would be an artefact of its sampling order; the
    /// point is a uniform draw as for [`AskSource::AllDuplicates`]. This is the behaviour kernel far from
    /// all data, where D = +∞ and K = 0 exactly, and EI where it underflows to 0.
    FlatAcquisition,
    /// Several of DIRECT's candidates shared the best acquisition value (to a relative 1e-9), so which
    /// one DIRECT returns would be an artefact of its sampling lattice, the same in every run: the
    /// point is instead a uniform draw in the box with that value (the first of 256 drawn), or, when
    /// none of the draws reaches it, one of the tied candidates picked uniformly. This is the plateau at
    /// the start of mountain car and acrobot, where every evaluated policy scores the same and the
    /// variance is at its prior value everywhere far from the data.
    TiedAcquisition,
}

/// What a [`BayesOpt`] reports to its [`Observer`]s.
///
/// ```
/// use bbk_core::bo::Event;
/// use bbk_core::gp::RepairStats;
///
/// let event = Event::Told {
///     index: 0,
///     theta: &[0.5],
///     value: 1.0,
///     best_value: 1.0,
///     gram_repairs: RepairStats::default(),
///     clipped_estimates: None,
/// };
/// assert!(matches!(event, Event::Told { index: 0, .. }));
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum Event<'a> {
    /// [`BayesOpt::ask`] chose a point.
    Asked {
        /// The point returned.
        theta: &'a [f64],
        /// Where it came from.
        source: AskSource,
        /// The acquisition value at θ; `None` for an initial random point.
        acquisition_value: Option<f64>,
        /// Acquisition evaluations DIRECT used (0 for an initial random point).
        direct_evaluations: usize,
        /// Wall-clock seconds the ask took, refit included.
        seconds: f64,
    },
    /// [`BayesOpt::tell`] accepted an observation.
    Told {
        /// Zero-based index of the observation.
        index: usize,
        /// Its point.
        theta: &'a [f64],
        /// Its value.
        value: f64,
        /// The best value so far, this one included.
        best_value: f64,
        /// Repairs of the covariance so far, over every GP the optimiser has held
        /// ([`BayesOpt::repair_stats`]).
        gram_repairs: RepairStats,
        /// Clipped pairwise estimates of the kernel's data, this observation included
        /// ([`BayesOpt::clipped_estimates`]); `None` for kernels that estimate nothing.
        clipped_estimates: Option<ClippedEstimates>,
    },
    /// The hyper-parameters were refitted by maximum marginal likelihood.
    Refit {
        /// Observations the fit used.
        observations: usize,
        /// Log marginal likelihood at the chosen hyper-parameters.
        log_marginal_likelihood: f64,
        /// Likelihood evaluations the search used.
        evaluations: usize,
        /// Starts the search ran: all of them, or the warm start alone between full sets
        /// ([`HyperPolicy::Refit`](super::HyperPolicy::Refit)), or the warm start and then all of them
        /// when its optimum moved.
        starts: usize,
        /// Wall time of the fit, in seconds (part of the ask's [`Event::Asked`] `seconds`).
        seconds: f64,
    },
}

/// A plug-in that is told what the optimiser does (logging, progress, checkpoints), in the manner of
/// argmin's observers. The library itself prints nothing.
///
/// Closures `FnMut(&Event<'_>)` are observers:
///
/// ```
/// use std::sync::{Arc, Mutex};
/// use bbk_core::bo::{BayesOpt, BayesOptConfig, Event};
/// use bbk_core::gp::GpConfig;
/// use bbk_core::kernel::Matern52;
/// use rand::SeedableRng;
///
/// # fn main() -> bbk_core::Result<()> {
/// let config = BayesOptConfig::new(vec![(0.0, 1.0)])?.with_inner_budget(100)?;
/// let mut optimiser = BayesOpt::for_points(config, GpConfig::new(Matern52::new(&[0.2])?))?;
/// let told = Arc::new(Mutex::new(Vec::new()));
/// let sink = Arc::clone(&told);
/// optimiser.add_observer(move |event: &Event<'_>| {
///     if let Event::Told { value, .. } = event {
///         sink.lock().unwrap().push(*value);
///     }
/// });
/// let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
/// for _ in 0..3 {
///     let theta = optimiser.ask(&mut rng)?;
///     optimiser.tell_point(&theta, (6.0 * theta[0]).sin())?;
/// }
/// assert_eq!(told.lock().unwrap().len(), 3);
/// # Ok(())
/// # }
/// ```
pub trait Observer {
    /// Called once per event, after the optimiser's state has been updated.
    fn observe(&mut self, event: &Event<'_>);
}

impl<F: FnMut(&Event<'_>)> Observer for F {
    fn observe(&mut self, event: &Event<'_>) {
        self(event);
    }
}
