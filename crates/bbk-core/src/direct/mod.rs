//! DIRECT global optimisation (Jones, Perttunen & Stuckman 1993) and its locally biased variant
//! DIRECT-L (Gablonsky & Kelley 2001), with a batch objective interface.
//!
//! # Algorithm
//!
//! The box is mapped to the unit cube, which is the first hyperrectangle; its centre is sampled.
//! Every iteration then
//!
//! 1. picks the *potentially optimal* rectangles: those on the lower-right convex hull of the
//!    points `(size, f(centre))` that could hold the best value for some Lipschitz constant
//!    `K > 0`, and whose lower bound `f(c) - K·size` improves the best value `f_min` by at least
//!    `ε·|f_min|` (Jones' ε test);
//! 2. trisects each of them along its longest sides: with δ one third of the longest side, the
//!    points `c ± δ e_i` are sampled for every longest dimension `i`, the dimensions are ordered by
//!    `w_i = min(f(c + δ e_i), f(c - δ e_i))`, and the rectangle is trisected along the best
//!    dimension first, so the best new points end up in the largest sub-rectangles.
//!
//! All side lengths are powers of three, so a rectangle is described exactly by integer division
//! counts per dimension, and only a few distinct sizes ("size classes") occur. Each class keeps its
//! rectangles in a min-heap on the centre value; the hull is computed over the class minima only.
//!
//! # Variants
//!
//! * [`DirectVariant::Original`] (Jones' DIRECT, scipy's `locally_biased=False`): the size of a
//!   rectangle is half its diagonal; rectangles with `k` divisions on `n - p` sides and `k + 1` on
//!   `p` sides form one class. When a class minimum is selected, all rectangles of that class whose
//!   centre value ties with it (within `1e-13`) are divided too, as in Jones' paper. The selection
//!   is scipy's, which differs from the textbook test (step 1 above): a class minimum that is
//!   strictly below every larger class minimum but for which no `K > 0` exists (it lies above the
//!   hull) is selected too, without the ε test; the ε test is applied only when such a `K`
//!   exists. This reproduces scipy's evaluation counts exactly. It comes from scipy's
//!   `direct_dirchoose_` (`scipy/optimize/_direct/DIRsubrout.c`), where the rejection
//!   `goto L60` of the `helpgreater > helplower` branch became the body of an `if (logfile)`
//!   when its `fprintf` was commented out, so it only happens with `disp=True`.
//! * [`DirectVariant::OriginalTextbook`]: the same sizes and ties with the textbook test. It needs
//!   far fewer evaluations on eight of the nine standard test functions (Shekel 5: 155 against
//!   989) but more on Shubert (2946 against 1955).
//! * [`DirectVariant::LocallyBiased`] (DIRECT-L, scipy's default): the size of a rectangle is its
//!   longest side (an ∞-norm measure, so far fewer classes) and only one rectangle per class is
//!   divided per iteration, which makes the search markedly more local. It uses the textbook test
//!   (scipy's DIRECT-L has the same quirk; the textbook test needs fewer evaluations than scipy on
//!   all nine test functions).
//!
//! Tie-breaking and division order follow Gablonsky's DIRECT 2.0.4 as shipped in scipy
//! (`scipy/optimize/_direct`).
//!
//! # Batch interface
//!
//! The objective sees all new points of one iteration at once, as a row-major [`Batch`], and
//! writes one value per point. An expensive objective (for example an acquisition function over a
//! Gaussian process) can evaluate the whole batch in one multithreaded pass. The points of a batch
//! are exactly those the serial algorithm would evaluate, in the same order. Use
//! [`minimize_scalar`] for a plain `|x: &[f64]| -> f64` closure.
//!
//! # Objective values
//!
//! `+∞` marks an infeasible point (for example a hidden constraint): it is never reported as the
//! best point, and when the hull is computed an infeasible class minimum counts as one more than
//! the largest finite value seen so far, so infeasible regions are still explored, but last. NaN
//! and `-∞` are rejected with [`Error::BadObjectiveValue`] naming the evaluation index.
//!
//! # Stopping
//!
//! The rules are checked after every iteration (and after the initial sampling), in this order:
//! volume of the best point's rectangle ≤ `volume_tolerance` ([`DirectStop::MinVolume`]); its size
//! (longest side for DIRECT-L, half diagonal for DIRECT, both in unit-cube coordinates) ≤
//! `length_tolerance` ([`DirectStop::MinLength`]); target reached, i.e.
//! `(f_best - target) / |target| ≤ target_relative_tolerance` (absolute when `target == 0`,
//! [`DirectStop::TargetReached`]); the iteration limit ([`DirectStop::MaxIterations`]).
//!
//! `max_evaluations` is a hard cap: the objective never sees more points in total. When the
//! rectangles selected in the last iteration need more points than remain, they are divided in
//! selection order while their full `2·|I|` points fit; the first one that does not fit is
//! trisected along only as many of its longest sides (lowest indices first) as the remaining budget
//! allows, and the others are left undivided. The run then stops with
//! [`DirectStop::MaxEvaluations`]; with an odd remainder one evaluation may stay unused.
//!
//! # Example
//!
//! ```
//! use bbk_core::direct::{minimize, minimize_scalar, Batch, DirectOptions, DirectStop, DirectVariant};
//!
//! # fn main() -> bbk_core::Result<()> {
//! let bounds = [(-5.0, 10.0), (0.0, 15.0)];
//! let options = DirectOptions::default()
//!     .with_variant(DirectVariant::LocallyBiased)
//!     .with_max_evaluations(500)?
//!     .with_target(0.397_887_357_729_738)?;
//!
//! // Batch form: one call per iteration, all new points at once.
//! let result = minimize(&options, &bounds, |batch: &Batch<'_>, out: &mut [f64]| {
//!     for (i, value) in out.iter_mut().enumerate() {
//!         *value = bbk_core::direct::test_functions::branin(batch.point(i));
//!     }
//! })?;
//! assert_eq!(result.stop, DirectStop::TargetReached);
//! assert!(result.evaluations <= 500);
//! assert!((result.fun - 0.397_887_357_729_738).abs() < 1e-4);
//!
//! // Scalar form.
//! let same = minimize_scalar(&options, &bounds, bbk_core::direct::test_functions::branin)?;
//! assert_eq!(same.x, result.x);
//! # Ok(())
//! # }
//! ```

pub mod test_functions;

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use crate::error::{Error, Result, ensure_finite, ensure_positive};

/// Which DIRECT variant to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum DirectVariant {
    /// Jones, Perttunen & Stuckman (1993) as scipy runs it (`locally_biased=False`): sizes are
    /// half-diagonals, ties within a size class are all divided, and a class minimum that no
    /// larger class matches or beats is selected even when no Lipschitz constant puts it on the
    /// convex hull (the ε test applies only when one does). See the module documentation.
    #[serde(rename = "direct")]
    Original,
    /// Jones, Perttunen & Stuckman (1993) with the textbook potentially-optimal test: like
    /// [`DirectVariant::Original`], but a rectangle must lie on the lower-right convex hull of
    /// `(size, f)` for some `K > 0` and pass the ε test with that `K`. Fewer evaluations than
    /// `Original` on eight of the nine standard test functions, more on Shubert.
    #[serde(rename = "direct-textbook")]
    OriginalTextbook,
    /// Gablonsky & Kelley (2001), DIRECT-L: sizes are longest sides, one rectangle per size class.
    /// scipy's default `locally_biased=True`.
    #[default]
    #[serde(rename = "direct-l")]
    LocallyBiased,
}

/// Validated options of [`minimize`]. Build with [`Default`] and the setters, which check their
/// argument and return `Err(Error::InvalidParameter)` when it is out of range.
#[derive(Debug, Clone, PartialEq)]
pub struct DirectOptions {
    variant: DirectVariant,
    max_evaluations: usize,
    max_iterations: usize,
    epsilon: f64,
    target: Option<f64>,
    target_relative_tolerance: f64,
    volume_tolerance: f64,
    length_tolerance: f64,
}

impl Default for DirectOptions {
    fn default() -> Self {
        Self {
            variant: DirectVariant::LocallyBiased,
            max_evaluations: 2000,
            max_iterations: usize::MAX,
            epsilon: 1e-4,
            target: None,
            target_relative_tolerance: 1e-4,
            volume_tolerance: 1e-16,
            length_tolerance: 1e-6,
        }
    }
}

fn check_unit_interval(name: &'static str, value: f64) -> Result<f64> {
    if (0.0..=1.0).contains(&value) {
        Ok(value)
    } else {
        Err(Error::InvalidParameter {
            name,
            value,
            reason: "must lie in [0, 1]",
        })
    }
}

#[allow(clippy::cast_precision_loss)]
fn usize_as_f64(n: usize) -> f64 {
    n as f64
}

impl DirectOptions {
    /// Sets the variant (default [`DirectVariant::LocallyBiased`]).
    #[must_use]
    pub fn with_variant(mut self, variant: DirectVariant) -> Self {
        self.variant = variant;
        self
    }

    /// Sets the hard cap on objective evaluations (default 2000). Must be at least 1 and at most
    /// [`MAX_DIRECT_EVALUATIONS`](crate::limits::MAX_DIRECT_EVALUATIONS).
    pub fn with_max_evaluations(mut self, max_evaluations: usize) -> Result<Self> {
        crate::limits::check_count(
            "max_evaluations",
            max_evaluations as u64,
            crate::limits::MAX_DIRECT_EVALUATIONS,
        )?;
        self.max_evaluations = max_evaluations;
        Ok(self)
    }

    /// Sets the iteration limit (default: none). The initial sampling counts as iteration 1, as in
    /// scipy's `nit`. Must be at least 1.
    pub fn with_max_iterations(mut self, max_iterations: usize) -> Result<Self> {
        if max_iterations == 0 {
            return Err(Error::InvalidParameter {
                name: "max_iterations",
                value: 0.0,
                reason: "must be at least 1",
            });
        }
        self.max_iterations = max_iterations;
        Ok(self)
    }

    /// Sets Jones' ε of the potentially-optimal test (default `1e-4`). Must be finite and `>= 0`.
    pub fn with_epsilon(mut self, epsilon: f64) -> Result<Self> {
        if !(epsilon.is_finite() && epsilon >= 0.0) {
            return Err(Error::InvalidParameter {
                name: "epsilon",
                value: epsilon,
                reason: "must be finite and >= 0",
            });
        }
        self.epsilon = epsilon;
        Ok(self)
    }

    /// Sets a known or acceptable minimum value: the run stops once
    /// `(f_best - target) / |target| <= target_relative_tolerance` (absolute if `target == 0`).
    pub fn with_target(mut self, target: f64) -> Result<Self> {
        if !target.is_finite() {
            return Err(Error::InvalidParameter {
                name: "target",
                value: target,
                reason: "must be finite",
            });
        }
        self.target = Some(target);
        Ok(self)
    }

    /// Removes the target-value stop.
    #[must_use]
    pub fn without_target(mut self) -> Self {
        self.target = None;
        self
    }

    /// Sets the tolerance of the target stop (default `1e-4`). Must lie in `[0, 1]`.
    pub fn with_target_relative_tolerance(mut self, tolerance: f64) -> Result<Self> {
        self.target_relative_tolerance =
            check_unit_interval("target_relative_tolerance", tolerance)?;
        Ok(self)
    }

    /// Stops when the volume of the best point's rectangle, relative to the whole box, is at most
    /// this (default `1e-16`, scipy's `vol_tol`; `0` disables). Must lie in `[0, 1]`.
    pub fn with_volume_tolerance(mut self, tolerance: f64) -> Result<Self> {
        self.volume_tolerance = check_unit_interval("volume_tolerance", tolerance)?;
        Ok(self)
    }

    /// Stops when the size of the best point's rectangle in unit-cube coordinates (longest side
    /// for DIRECT-L, half diagonal for DIRECT) is at most this (default `1e-6`, scipy's `len_tol`;
    /// `0` disables). Must lie in `[0, 1]`.
    pub fn with_length_tolerance(mut self, tolerance: f64) -> Result<Self> {
        self.length_tolerance = check_unit_interval("length_tolerance", tolerance)?;
        Ok(self)
    }

    /// The variant.
    pub fn variant(&self) -> DirectVariant {
        self.variant
    }
    /// The evaluation cap.
    pub fn max_evaluations(&self) -> usize {
        self.max_evaluations
    }
    /// The iteration limit.
    pub fn max_iterations(&self) -> usize {
        self.max_iterations
    }
    /// Jones' ε.
    pub fn epsilon(&self) -> f64 {
        self.epsilon
    }
    /// The target value, if any.
    pub fn target(&self) -> Option<f64> {
        self.target
    }
}

/// Why [`minimize`] stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum DirectStop {
    /// The evaluation budget is spent (or too little is left to divide any rectangle).
    MaxEvaluations,
    /// The iteration limit was reached.
    MaxIterations,
    /// The best value is within the relative tolerance of the target.
    TargetReached,
    /// The best point's rectangle is smaller in volume than `volume_tolerance`.
    MinVolume,
    /// The best point's rectangle is smaller than `length_tolerance`.
    MinLength,
    /// Every selected rectangle is already as small as floating point resolves (side `3^-30` of
    /// the box), so no further division is possible.
    ResolutionLimit,
}

/// The outcome of [`minimize`].
#[derive(Debug, Clone, PartialEq)]
pub struct DirectResult {
    /// Best point found, in the original coordinates.
    pub x: Vec<f64>,
    /// Objective value at `x` (`+∞` only if every evaluated point was infeasible).
    pub fun: f64,
    /// Number of objective evaluations (points) done; never more than `max_evaluations`.
    pub evaluations: usize,
    /// Zero-based index of the evaluation that produced `x`.
    pub best_evaluation: usize,
    /// Number of iterations; the initial sampling is iteration 1.
    pub iterations: usize,
    /// Why the run stopped.
    pub stop: DirectStop,
}

/// A contiguous, row-major view of the points of one iteration.
#[derive(Debug, Clone, Copy)]
pub struct Batch<'a> {
    data: &'a [f64],
    dim: usize,
}

impl<'a> Batch<'a> {
    /// Number of points.
    pub fn len(&self) -> usize {
        self.data.len() / self.dim
    }
    /// Whether the batch has no points (never the case for batches passed to an objective).
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }
    /// Dimension of each point.
    pub fn dim(&self) -> usize {
        self.dim
    }
    /// The `i`-th point. Panics if `i >= len()`.
    pub fn point(&self, i: usize) -> &'a [f64] {
        &self.data[i * self.dim..(i + 1) * self.dim]
    }
    /// All points, row-major (`len() * dim()` values).
    pub fn as_flat(&self) -> &'a [f64] {
        self.data
    }
    /// Iterator over the points.
    pub fn iter(&self) -> impl ExactSizeIterator<Item = &'a [f64]> + 'a {
        self.data.chunks_exact(self.dim)
    }
}

/// Deepest division count of a side; `3^-31`, the offset of the children of such a rectangle,
/// is still well resolved in `[0, 1]`.
const MAX_COUNT: u8 = 30;

/// Tie tolerance of Jones' "divide all rectangles of the class with the same value" rule, as in
/// Gablonsky's `DIRDoubleInsert`.
const TIE_TOLERANCE: f64 = 1e-13;

/// A heap entry: one rectangle, ordered by (centre value, insertion sequence), smallest first.
#[derive(Debug, Clone, Copy)]
struct Entry {
    f: f64,
    seq: u64,
    id: u32,
}

impl PartialEq for Entry {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}
impl Eq for Entry {}
impl PartialOrd for Entry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Entry {
    fn cmp(&self, other: &Self) -> Ordering {
        // Reversed: BinaryHeap is a max-heap, we want the smallest (f, seq) on top.
        other
            .f
            .total_cmp(&self.f)
            .then_with(|| other.seq.cmp(&self.seq))
    }
}

/// A rectangle chosen for division in the current iteration.
#[derive(Debug, Clone, Copy)]
struct Pick {
    entry: Entry,
    class: usize,
}

struct State {
    n: usize,
    variant: DirectVariant,
    lower: Vec<f64>,
    width: Vec<f64>,
    upper: Vec<f64>,
    /// Centres in unit-cube coordinates, `n` per rectangle.
    centers: Vec<f64>,
    /// Division counts per side, `n` per rectangle.
    counts: Vec<u8>,
    /// Centre values (`+∞` = infeasible).
    values: Vec<f64>,
    /// Per size class, the rectangles not yet divided further.
    classes: Vec<BinaryHeap<Entry>>,
    /// Size measure of each class.
    class_size: Vec<f64>,
    seq: u64,
    best_id: usize,
    best_f: f64,
    max_finite: f64,
    evaluations: usize,
    // Reusable buffers.
    batch: Vec<f64>,
    out: Vec<f64>,
    picks: Vec<Pick>,
    cand: Vec<(usize, Entry)>,
    alive: Vec<bool>,
    plan: Vec<(usize, usize, usize)>,
    order: Vec<(f64, usize, usize)>,
}

impl State {
    fn new(options: &DirectOptions, bounds: &[(f64, f64)]) -> Self {
        let n = bounds.len();
        let lower: Vec<f64> = bounds.iter().map(|b| b.0).collect();
        let upper: Vec<f64> = bounds.iter().map(|b| b.1).collect();
        let width: Vec<f64> = bounds.iter().map(|b| b.1 - b.0).collect();
        let reserve = options.max_evaluations.min(1 << 20);
        let max_level = usize::from(MAX_COUNT) + 2;
        let nclasses = match options.variant {
            DirectVariant::LocallyBiased => max_level,
            DirectVariant::Original | DirectVariant::OriginalTextbook => max_level * n,
        };
        let class_size = (0..nclasses)
            .map(|level| match options.variant {
                DirectVariant::LocallyBiased => pow3(level),
                DirectVariant::Original | DirectVariant::OriginalTextbook => {
                    let (k, p) = (level / n, level % n);
                    let side = pow3(k);
                    0.5 * side * (usize_as_f64(n - p) + usize_as_f64(p) / 9.0).sqrt()
                }
            })
            .collect();
        Self {
            n,
            variant: options.variant,
            lower,
            width,
            upper,
            centers: Vec::with_capacity(reserve * n),
            counts: Vec::with_capacity(reserve * n),
            values: Vec::with_capacity(reserve),
            classes: (0..nclasses).map(|_| BinaryHeap::new()).collect(),
            class_size,
            seq: 0,
            best_id: 0,
            best_f: f64::INFINITY,
            max_finite: f64::NEG_INFINITY,
            evaluations: 0,
            batch: Vec::new(),
            out: Vec::new(),
            picks: Vec::new(),
            cand: Vec::new(),
            alive: Vec::new(),
            plan: Vec::new(),
            order: Vec::new(),
        }
    }

    /// Size class of rectangle `id`.
    fn class_of(&self, id: usize) -> usize {
        let c = &self.counts[id * self.n..(id + 1) * self.n];
        let k = c.iter().copied().min().unwrap_or(0);
        match self.variant {
            DirectVariant::LocallyBiased => usize::from(k),
            DirectVariant::Original | DirectVariant::OriginalTextbook => {
                let p = c.iter().filter(|&&x| x > k).count();
                usize::from(k) * self.n + p
            }
        }
    }

    fn insert(&mut self, id: usize) {
        let class = self.class_of(id);
        let f = self.values[id];
        self.seq += 1;
        #[allow(clippy::cast_possible_truncation)]
        self.classes[class].push(Entry {
            f,
            seq: self.seq,
            id: id as u32,
        });
    }

    /// Appends the scaled point of unit-cube centre `c` to the batch buffer.
    fn push_point(&mut self, id: usize) {
        for j in 0..self.n {
            let c = self.centers[id * self.n + j];
            let x = (self.lower[j] + c * self.width[j]).clamp(self.lower[j], self.upper[j]);
            self.batch.push(x);
        }
    }

    /// Calls the objective on the batch buffer and checks and records the values of rectangles
    /// `first_id..`; updates the best point in evaluation order (first strict improvement wins).
    fn evaluate<F: FnMut(&Batch<'_>, &mut [f64])>(
        &mut self,
        objective: &mut F,
        first_id: usize,
    ) -> Result<()> {
        let m = self.batch.len() / self.n;
        self.out.clear();
        self.out.resize(m, f64::NAN);
        objective(
            &Batch {
                data: &self.batch,
                dim: self.n,
            },
            &mut self.out,
        );
        for (i, &v) in self.out.iter().enumerate() {
            if v.is_nan() || v == f64::NEG_INFINITY {
                return Err(Error::BadObjectiveValue {
                    evaluation: self.evaluations + i,
                    value: v,
                    reason: "objective values must not be NaN or -inf (+inf marks an infeasible point)",
                });
            }
        }
        for (i, &v) in self.out.iter().enumerate() {
            self.values[first_id + i] = v;
            if v.is_finite() && v > self.max_finite {
                self.max_finite = v;
            }
            if v < self.best_f {
                self.best_f = v;
                self.best_id = first_id + i;
            }
        }
        self.evaluations += m;
        Ok(())
    }

    /// Allocates a child of `parent`: same centre and counts, value to be filled in.
    fn new_child(&mut self, parent: usize) -> usize {
        let id = self.values.len();
        let n = self.n;
        self.centers
            .extend_from_within(parent * n..(parent + 1) * n);
        self.counts.extend_from_within(parent * n..(parent + 1) * n);
        self.values.push(f64::NAN);
        id
    }

    /// Value used by the hull for a class minimum (infeasible = worse than anything seen).
    fn hull_value(&self, f: f64) -> f64 {
        if f.is_finite() {
            f
        } else if self.max_finite.is_finite() {
            self.max_finite + 1.0
        } else {
            0.0
        }
    }

    /// Selects the potentially optimal rectangles into `self.picks` (removing them from their
    /// heaps), biggest class first, then (DIRECT only) the ties of each selected class minimum.
    fn select(&mut self, epsilon: f64) {
        self.cand.clear();
        for (class, heap) in self.classes.iter().enumerate() {
            if let Some(top) = heap.peek() {
                self.cand.push((class, *top));
            }
        }
        self.picks.clear();
        let fmin = if self.best_f.is_finite() {
            self.best_f
        } else {
            self.hull_value(self.best_f)
        };
        let threshold = fmin - epsilon * fmin.abs();
        let m = self.cand.len();
        self.alive.clear();
        self.alive.resize(m, true);
        // Candidates are in class order (largest rectangles first) and are decided smallest first,
        // so `alive[i]` is final for every smaller candidate `i > j` when `j` is decided.
        let staircase = self.variant == DirectVariant::Original;
        for j in (0..m).rev() {
            let (cj, ej) = self.cand[j];
            let (dj, fj) = (self.class_size[cj], self.hull_value(ej.f));
            let mut lower = f64::INFINITY; // K must be <= lower (constraints from larger rectangles)
            let mut greater = 0.0_f64; // K must be >= greater (constraints from smaller ones)
            let mut ok = true;
            for (i, &(ci, ei)) in self.cand.iter().enumerate() {
                if i == j {
                    continue;
                }
                let (di, fi) = (self.class_size[ci], self.hull_value(ei.f));
                if di > dj {
                    if fi <= fj {
                        ok = false;
                        break;
                    }
                    lower = lower.min((fi - fj) / (di - dj));
                } else if fi < fj && (!staircase || self.alive[i]) {
                    greater = greater.max((fj - fi) / (dj - di));
                }
            }
            let keep = if !ok {
                false
            } else if greater <= lower {
                fj - lower * dj <= threshold
            } else {
                // No K > 0 puts j on the hull. Textbook: rejected. scipy's DIRECT (see the module
                // documentation): kept, without the ε test.
                staircase
            };
            if !keep {
                self.alive[j] = false;
            }
        }
        for j in 0..m {
            if self.alive[j] {
                let (cj, ej) = self.cand[j];
                self.picks.push(Pick {
                    entry: ej,
                    class: cj,
                });
            }
        }
        for p in &self.picks {
            self.classes[p.class].pop();
        }
        if self.variant != DirectVariant::LocallyBiased {
            let heads = self.picks.len();
            for h in 0..heads {
                let Pick { entry, class } = self.picks[h];
                while let Some(top) = self.classes[class].peek() {
                    if top.f - entry.f <= TIE_TOLERANCE {
                        let top = *top;
                        self.classes[class].pop();
                        self.picks.push(Pick { entry: top, class });
                    } else {
                        break;
                    }
                }
            }
        }
    }
}

fn pow3(k: usize) -> f64 {
    let k = i32::try_from(k).unwrap_or(i32::MAX);
    3f64.powi(-k)
}

/// Validates bounds; returns an error naming the first bad dimension.
fn check_bounds(bounds: &[(f64, f64)]) -> Result<()> {
    if bounds.is_empty() {
        return Err(Error::Empty { what: "bounds" });
    }
    for (dim, &(lower, upper)) in bounds.iter().enumerate() {
        let bad = Error::InvalidBounds { dim, lower, upper };
        ensure_finite("bounds", &[lower, upper]).map_err(|_| bad.clone())?;
        // The width must be finite too (e.g. [-1e308, 1e308] is not usable).
        ensure_positive("bounds width", upper - lower).map_err(|_| bad)?;
    }
    Ok(())
}

/// Minimises a scalar objective `f(x)` over the box `bounds` with DIRECT; see the
/// [module documentation](self). Equivalent to [`minimize`] with a batch closure that evaluates
/// the points one by one, in order.
pub fn minimize_scalar<F>(
    options: &DirectOptions,
    bounds: &[(f64, f64)],
    mut objective: F,
) -> Result<DirectResult>
where
    F: FnMut(&[f64]) -> f64,
{
    minimize(options, bounds, |batch: &Batch<'_>, out: &mut [f64]| {
        for (value, x) in out.iter_mut().zip(batch.iter()) {
            *value = objective(x);
        }
    })
}

/// Minimises a batch objective over the box `bounds` with DIRECT or DIRECT-L; see the
/// [module documentation](self).
///
/// `objective(batch, out)` must write `out[i] = f(batch.point(i))` for every point; it is called
/// once per iteration with all the new points of that iteration (the first call holds the centre of
/// the box only). Values are `+∞` for infeasible points; NaN or `-∞` abort the run with
/// [`Error::BadObjectiveValue`].
///
/// # Errors
///
/// [`Error::Empty`] for empty `bounds`, [`Error::InvalidBounds`] for a dimension whose bounds are
/// not finite with `lower < upper` (and a finite width), [`Error::BadObjectiveValue`] for NaN or
/// `-∞` objective values.
pub fn minimize<F>(
    options: &DirectOptions,
    bounds: &[(f64, f64)],
    mut objective: F,
) -> Result<DirectResult>
where
    F: FnMut(&Batch<'_>, &mut [f64]),
{
    check_bounds(bounds)?;
    let mut st = State::new(options, bounds);
    let n = st.n;
    let max_ev = options.max_evaluations;

    // Iteration 1: the centre, then the 2n points of the first trisection.
    st.centers.resize(n, 0.5);
    st.counts.resize(n, 0);
    st.values.push(f64::NAN);
    st.batch.clear();
    st.push_point(0);
    st.evaluate(&mut objective, 0)?;
    let mut iterations = 1;
    let mut stop = None;
    if max_ev < 3 {
        stop = Some(DirectStop::MaxEvaluations);
        st.insert(0);
    } else {
        let dims = ((max_ev - 1) / 2).min(n);
        st.picks.clear();
        st.picks.push(Pick {
            entry: Entry {
                f: st.values[0],
                seq: 0,
                id: 0,
            },
            class: 0,
        });
        let planned = st.divide_picks(&mut objective, dims * 2)?;
        debug_assert_eq!(planned, dims * 2);
        if st.evaluations + 2 > max_ev {
            stop = Some(DirectStop::MaxEvaluations);
        }
    }
    if stop.is_none() {
        stop = st.check_stops(options);
    }

    while stop.is_none() {
        if iterations >= options.max_iterations {
            stop = Some(DirectStop::MaxIterations);
            break;
        }
        // Between iterations, the caller may stop the run (an ask being interrupted).
        crate::interrupt::poll()?;
        iterations += 1;
        st.select(options.epsilon);
        let remaining = max_ev - st.evaluations;
        let used = st.divide_picks(&mut objective, remaining)?;
        if used == 0 {
            stop = Some(DirectStop::ResolutionLimit);
            break;
        }
        stop = st.check_stops(options);
        if stop.is_none() && st.evaluations + 2 > max_ev {
            stop = Some(DirectStop::MaxEvaluations);
        }
    }

    let best = st.best_id;
    let x: Vec<f64> = (0..n)
        .map(|j| {
            (st.lower[j] + st.centers[best * n + j] * st.width[j]).clamp(st.lower[j], st.upper[j])
        })
        .collect();
    Ok(DirectResult {
        x,
        fun: st.values[best],
        evaluations: st.evaluations,
        best_evaluation: best,
        iterations,
        stop: stop.unwrap_or(DirectStop::MaxIterations),
    })
}

impl State {
    /// Divides the rectangles in `self.picks` within a budget of `budget` evaluations, as one
    /// batch. Returns the number of evaluations used (0 if nothing could be divided, in which case
    /// all picks are returned to their classes).
    fn divide_picks<F: FnMut(&Batch<'_>, &mut [f64])>(
        &mut self,
        objective: &mut F,
        budget: usize,
    ) -> Result<usize> {
        let n = self.n;
        self.plan.clear();
        self.batch.clear();
        let first_child = self.values.len();
        let mut used = 0;
        let mut cut = false;
        for p in 0..self.picks.len() {
            let id = self.picks[p].entry.id as usize;
            let c = &self.counts[id * n..(id + 1) * n];
            let k = c.iter().copied().min().unwrap_or(0);
            let longest = c.iter().filter(|&&x| x == k).count();
            if cut || k >= MAX_COUNT || budget - used < 2 {
                // Not divided: back into its class with its original order key.
                let Pick { entry, class } = self.picks[p];
                self.classes[class].push(entry);
                continue;
            }
            let mut take = longest;
            if used + 2 * longest > budget {
                take = (budget - used) / 2;
                cut = true;
            }
            // Sample c ± δ e_i for the first `take` longest dimensions, in index order.
            let delta = pow3(usize::from(k) + 1);
            let start = self.values.len();
            let mut done = 0;
            for i in 0..n {
                if done == take {
                    break;
                }
                if self.counts[id * n + i] != k {
                    continue;
                }
                done += 1;
                for sign in [1.0, -1.0] {
                    let child = self.new_child(id);
                    self.centers[child * n + i] += sign * delta;
                    self.push_point(child);
                }
            }
            self.plan.push((id, start, take));
            used += 2 * take;
        }
        if used == 0 {
            return Ok(0);
        }
        self.evaluate(objective, first_child)?;
        for q in 0..self.plan.len() {
            let (id, start, take) = self.plan[q];
            self.finish_division(id, start, take);
        }
        Ok(used)
    }

    /// Sets the division counts of parent `id` and its `2·take` children starting at `start`
    /// (pairs in dimension order, `+δ` first), then inserts them into their classes.
    fn finish_division(&mut self, id: usize, start: usize, take: usize) {
        let n = self.n;
        let k = self.counts[id * n..(id + 1) * n]
            .iter()
            .copied()
            .min()
            .unwrap_or(0);
        // Pair t (dimension order, as sampled) belongs to dimension i; order the pairs by
        // w = min(f+, f-), stably, so equal w keep the lower dimension first.
        self.order.clear();
        let mut t = 0;
        for i in 0..n {
            if t == take {
                break;
            }
            if self.counts[id * n + i] != k {
                continue;
            }
            let w = self.values[start + 2 * t].min(self.values[start + 2 * t + 1]);
            self.order.push((w, i, t));
            t += 1;
        }
        self.order.sort_by(|a, b| a.0.total_cmp(&b.0));
        // Trisect along the dimensions in order of increasing w: dimension order[s] is cut in the
        // parent and in all pairs of rank >= s, so the best pair keeps the largest rectangles.
        for s in 0..self.order.len() {
            let dim = self.order[s].1;
            self.counts[id * n + dim] = k + 1;
            for r in s..self.order.len() {
                let c1 = start + 2 * self.order[r].2;
                self.counts[c1 * n + dim] = k + 1;
                self.counts[(c1 + 1) * n + dim] = k + 1;
            }
        }
        for c in start..start + 2 * take {
            self.insert(c);
        }
        self.insert(id);
    }

    fn check_stops(&self, options: &DirectOptions) -> Option<DirectStop> {
        let n = self.n;
        let c = &self.counts[self.best_id * n..(self.best_id + 1) * n];
        if options.volume_tolerance > 0.0 {
            let total: usize = c.iter().map(|&x| usize::from(x)).sum();
            if pow3(total) <= options.volume_tolerance {
                return Some(DirectStop::MinVolume);
            }
        }
        if options.length_tolerance > 0.0
            && self.class_size[self.class_of(self.best_id)] <= options.length_tolerance
        {
            return Some(DirectStop::MinLength);
        }
        if let Some(target) = options.target {
            let gap = self.best_f - target;
            let rel = if target == 0.0 {
                gap
            } else {
                gap / target.abs()
            };
            if rel <= options.target_relative_tolerance {
                return Some(DirectStop::TargetReached);
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lb_options() -> DirectOptions {
        DirectOptions::default()
    }

    /// Puts a rectangle with the given value into class `class` (counts are irrelevant here).
    fn add(st: &mut State, class: usize, f: f64) {
        let id = st.values.len();
        st.values.push(f);
        st.centers.extend(std::iter::repeat_n(0.5, st.n));
        st.counts.extend(std::iter::repeat_n(0, st.n));
        st.seq += 1;
        #[allow(clippy::cast_possible_truncation)]
        st.classes[class].push(Entry {
            f,
            seq: st.seq,
            id: id as u32,
        });
        if f < st.best_f {
            st.best_f = f;
            st.best_id = id;
        }
    }

    fn picked_classes(st: &State) -> Vec<usize> {
        st.picks.iter().map(|p| p.class).collect()
    }

    #[test]
    fn hull_selection_on_a_hand_made_set() {
        // DIRECT-L sizes: class k has size 3^-k. Points (1, -1), (1/3, -2), (1/9, -1.5), (1/27, -3):
        // the lower-right hull is {(1/27, -3), (1, -1)}; (1/3, -2) lies above the segment.
        let bounds = [(0.0, 1.0), (0.0, 1.0)];
        let mut st = State::new(&lb_options(), &bounds);
        for (class, f) in [(0, -1.0), (1, -2.0), (2, -1.5), (3, -3.0)] {
            add(&mut st, class, f);
        }
        st.select(1e-4);
        assert_eq!(picked_classes(&st), vec![0, 3]);

        // A large ε rejects the small best rectangle: only the largest one remains.
        let mut st = State::new(&lb_options(), &bounds);
        for (class, f) in [(0, -1.0), (1, -2.0), (2, -1.5), (3, -3.0)] {
            add(&mut st, class, f);
        }
        st.select(0.5);
        assert_eq!(picked_classes(&st), vec![0]);

        // A larger rectangle with an equal value disqualifies a smaller one (K > 0 required),
        // and a smaller rectangle with a worse value does not disqualify a larger one.
        let mut st = State::new(&lb_options(), &bounds);
        for (class, f) in [(0, 5.0), (1, -2.0), (2, -2.0), (3, 0.0)] {
            add(&mut st, class, f);
        }
        st.select(1e-4);
        assert_eq!(picked_classes(&st), vec![0, 1]);
    }

    #[test]
    fn original_keeps_class_minima_below_every_larger_class_textbook_does_not() {
        // Half-diagonal classes in d = 2: sizes 0.707, 0.527, 0.236, 0.176. Values -1, -1.5,
        // -1.2, -3: class 2 is beaten by the larger class 1 (rejected by both rules); class 1
        // beats class 0 but lies above the hull segment from class 0 to class 3 (it needs
        // K <= 2.78 against class 0 and K >= 4.27 against class 3), so no K > 0 selects it;
        // scipy's DIRECT (our Original) still divides it.
        let bounds = [(0.0, 1.0), (0.0, 1.0)];
        let classes = [(0, -1.0), (1, -1.5), (2, -1.2), (3, -3.0)];
        let mut picked = Vec::new();
        for variant in [DirectVariant::Original, DirectVariant::OriginalTextbook] {
            let options = DirectOptions::default().with_variant(variant);
            let mut st = State::new(&options, &bounds);
            for (class, f) in classes {
                add(&mut st, class, f);
            }
            st.select(1e-4);
            picked.push(picked_classes(&st));
        }
        assert_eq!(picked[0], vec![0, 1, 3], "Original");
        assert_eq!(picked[1], vec![0, 3], "OriginalTextbook");
    }

    #[test]
    fn original_variant_divides_all_ties_of_a_selected_class() {
        let bounds = [(0.0, 1.0), (0.0, 1.0)];
        let options = DirectOptions::default().with_variant(DirectVariant::Original);
        let mut st = State::new(&options, &bounds);
        add(&mut st, 0, -1.0);
        add(&mut st, 0, -1.0);
        add(&mut st, 0, -0.5);
        st.select(1e-4);
        let ids: Vec<u32> = st.picks.iter().map(|p| p.entry.id).collect();
        assert_eq!(
            ids,
            vec![0, 1],
            "both tied minima, in insertion order, not the worse one"
        );

        let mut st = State::new(&lb_options(), &bounds);
        add(&mut st, 0, -1.0);
        add(&mut st, 0, -1.0);
        st.select(1e-4);
        assert_eq!(
            st.picks.len(),
            1,
            "DIRECT-L divides one rectangle per class"
        );
    }

    #[test]
    fn trisection_geometry_and_unit_cube_scaling() {
        // f = x0 + 10 x1 on [-3, 6] x [10, 13]: the first batch is the centre, the second the
        // four points centre ± (width/3) e_i, in dimension order, + first.
        let bounds = [(-3.0, 6.0), (10.0, 13.0)];
        let mut batches: Vec<Vec<f64>> = Vec::new();
        let options = DirectOptions::default()
            .with_max_evaluations(5)
            .expect("valid");
        let result = minimize(&options, &bounds, |b: &Batch<'_>, out: &mut [f64]| {
            batches.push(b.as_flat().to_vec());
            for (o, x) in out.iter_mut().zip(b.iter()) {
                *o = x[0] + 10.0 * x[1];
            }
        })
        .expect("runs");
        assert_eq!(batches.len(), 2);
        assert_eq!(batches[0], vec![1.5, 11.5]);
        let expected = [[4.5, 11.5], [-1.5, 11.5], [1.5, 12.5], [1.5, 10.5]];
        for (got, want) in batches[1].chunks(2).zip(expected.iter()) {
            assert!(
                (got[0] - want[0]).abs() < 1e-12 && (got[1] - want[1]).abs() < 1e-12,
                "{got:?} vs {want:?}"
            );
        }
        assert_eq!(result.evaluations, 5);
        assert_eq!(result.best_evaluation, 4);
        assert_eq!(result.stop, DirectStop::MaxEvaluations);

        // Division counts: dimension 1 has the better w, so it is cut first: its pair keeps
        // 3^-1 x 1 sides (class 0 in DIRECT-L terms), the pair of dimension 0 and the centre end
        // up 1/3 x 1/3.
        let mut st = State::new(&lb_options(), &bounds);
        st.centers.resize(2, 0.5);
        st.counts.resize(2, 0);
        st.values.push(0.0);
        st.picks.push(Pick {
            entry: Entry {
                f: 0.0,
                seq: 0,
                id: 0,
            },
            class: 0,
        });
        let mut obj = |b: &Batch<'_>, out: &mut [f64]| {
            for (o, x) in out.iter_mut().zip(b.iter()) {
                *o = x[0] + 10.0 * x[1];
            }
        };
        assert_eq!(st.divide_picks(&mut obj, 4).expect("ok"), 4);
        assert_eq!(&st.counts[0..2], &[1, 1], "centre");
        assert_eq!(&st.counts[2..4], &[1, 1], "pair of dimension 0, + side");
        assert_eq!(&st.counts[4..6], &[1, 1], "pair of dimension 0, - side");
        assert_eq!(
            &st.counts[6..8],
            &[0, 1],
            "pair of dimension 1 keeps its long side"
        );
        assert_eq!(&st.counts[8..10], &[0, 1]);
    }

    #[test]
    fn options_validate() {
        let o = DirectOptions::default();
        assert!(o.clone().with_max_evaluations(0).is_err());
        assert!(o.clone().with_max_iterations(0).is_err());
        assert!(o.clone().with_epsilon(f64::NAN).is_err());
        assert!(o.clone().with_epsilon(-1.0).is_err());
        assert!(o.clone().with_target(f64::INFINITY).is_err());
        assert!(o.clone().with_volume_tolerance(1.5).is_err());
        assert!(o.clone().with_length_tolerance(-0.1).is_err());
        assert!(o.clone().with_target_relative_tolerance(f64::NAN).is_err());
        assert!(o.with_epsilon(0.0).is_ok());
    }
}
