//! The one place that factorises covariance matrices.
//!
//! [`Cholesky`] holds the lower factor `L` of `A + jitter·I = L Lᵀ`. It is built by [`Cholesky::factor`],
//! which climbs a [`JitterLadder`] when the matrix is numerically indefinite, or by
//! [`Cholesky::factor_repairing`], which after the ladder clips eigenvalues ([`repair_psd`],
//! [`EigenvalueClip`]) of a matrix that is genuinely indefinite and reports what it did ([`Repair`]);
//! it is grown one row at a time
//! by [`Cholesky::append`] in O(n²) (a triangular solve) instead of the O(n³) of a fresh factorisation.
//! Everything downstream (posterior, log-determinant, marginal likelihood) uses triangular solves with
//! the factor; no inverse is ever formed.
//!
//! All operations run sequentially (`faer::Par::Seq`): a parallel reduction would make the result depend
//! on the thread count, and determinism at any thread count is a project rule. Parallelism is applied one
//! level up, over independent candidates.

use faer::linalg::cholesky::llt::factor::{LltError, LltRegularization, cholesky_in_place};
use faer::linalg::triangular_solve::{
    solve_lower_triangular_in_place, solve_upper_triangular_in_place,
};
use faer::reborrow::ReborrowMut;
use faer::{Mat, MatMut, MatRef, Par, Side};

use crate::error::{Error, Result};

/// How much diagonal jitter [`Cholesky::factor`] may add before it gives up.
///
/// The first attempt adds nothing. Each further attempt adds `relative · mean(diag A)`, starting at
/// `initial_relative` and multiplying by `growth`, until `max_relative` has been tried.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JitterLadder {
    initial_relative: f64,
    growth: f64,
    max_relative: f64,
}

impl Default for JitterLadder {
    /// Zero, then 1e-12 up to 1e-4 of the mean diagonal in steps of ×10 (10 attempts in all).
    fn default() -> Self {
        Self {
            initial_relative: 1e-12,
            growth: 10.0,
            max_relative: 1e-4,
        }
    }
}

impl JitterLadder {
    /// A ladder from `initial_relative` to `max_relative` by factors of `growth`.
    pub fn new(initial_relative: f64, growth: f64, max_relative: f64) -> Result<Self> {
        crate::error::ensure_positive("jitter initial_relative", initial_relative)?;
        crate::error::ensure_positive("jitter max_relative", max_relative)?;
        if !(growth.is_finite() && growth > 1.0) {
            return Err(Error::InvalidParameter {
                name: "jitter growth",
                value: growth,
                reason: "must be finite and > 1",
            });
        }
        if max_relative < initial_relative {
            return Err(Error::InvalidParameter {
                name: "jitter max_relative",
                value: max_relative,
                reason: "must be at least initial_relative",
            });
        }
        Ok(Self {
            initial_relative,
            growth,
            max_relative,
        })
    }

    /// A ladder that never adds jitter: the first failure is final.
    pub fn none() -> Self {
        Self {
            initial_relative: 0.0,
            growth: 10.0,
            max_relative: 0.0,
        }
    }

    /// The relative jitters tried after the jitter-free attempt.
    pub(crate) fn steps(&self) -> impl Iterator<Item = f64> + '_ {
        let mut next = self.initial_relative;
        std::iter::from_fn(move || {
            if next <= 0.0 || next > self.max_relative * (1.0 + 1e-9) {
                return None;
            }
            let current = next;
            next *= self.growth;
            Some(current)
        })
    }
}

/// How [`Cholesky::factor_repairing`] repairs a matrix that the jitter ladder cannot make positive
/// definite: eigenvalues below `floor_relative · mean(diag A)` are raised to that floor.
///
/// The floor is relative to the mean diagonal (1 if that is not positive), as the jitter is, so that the
/// repair does not depend on the scale of the covariance. The default, 1e-8, is far above the rounding
/// error of the eigendecomposition and reassembly (≈ n·ε·‖A‖, below 1e-12 of the mean diagonal for the
/// n ≤ a few thousand of Bayesian optimisation) and keeps the condition number of the repaired matrix
/// below about n·1e8.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EigenvalueClip {
    floor_relative: f64,
}

impl Default for EigenvalueClip {
    /// Floor 1e-8 of the mean diagonal.
    fn default() -> Self {
        Self {
            floor_relative: 1e-8,
        }
    }
}

impl EigenvalueClip {
    /// Clipping at `floor_relative` (finite, > 0) times the mean diagonal.
    pub fn new(floor_relative: f64) -> Result<Self> {
        crate::error::ensure_positive("eigenvalue clip floor_relative", floor_relative)?;
        Ok(Self { floor_relative })
    }

    /// The floor relative to the mean diagonal.
    pub fn floor_relative(&self) -> f64 {
        self.floor_relative
    }
}

/// What [`Cholesky::factor`] / [`Cholesky::factor_repairing`] had to do to the matrix before it
/// factorised.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub enum Repair {
    /// Nothing: `A = L Lᵀ`.
    #[default]
    None,
    /// Diagonal jitter from the ladder: `A + relative·mean(diag A)·I = L Lᵀ`.
    Jitter {
        /// The jitter relative to the mean diagonal.
        relative: f64,
    },
    /// The jitter ladder failed; the eigenvalues below `floor` were raised to `floor`, giving
    /// `Â = U max(Λ, floor) Uᵀ`, and `Â + relative_jitter·mean(diag A)·I = L Lᵀ` (the jitter is 0 unless
    /// rounding in the reassembly made `Â` fail to factorise).
    EigenvalueClip {
        /// How many eigenvalues were below `floor`.
        clipped: usize,
        /// The absolute floor, `floor_relative · mean(diag A)`.
        floor: f64,
        /// The smallest eigenvalue of `A` before clipping.
        min_eigenvalue: f64,
        /// Jitter added after clipping, relative to the mean diagonal (usually 0).
        relative_jitter: f64,
    },
}

/// Lower Cholesky factor of a symmetric positive-definite matrix plus the jitter it needed.
#[derive(Debug)]
pub struct Cholesky {
    /// `n × n`, lower triangle holds `L`, strict upper triangle is zero.
    lower: Mat<f64>,
    /// Rows and columns reserved in `lower` (faer does not report its capacity).
    capacity: usize,
    /// Absolute jitter that was added to the diagonal before factorising.
    jitter: f64,
    /// What the factorisation from scratch had to do to the matrix.
    repair: Repair,
}

impl Clone for Cholesky {
    /// A clone holds exactly its rows: the reserved capacity is not copied.
    fn clone(&self) -> Self {
        Self {
            lower: self.lower.clone(),
            capacity: self.lower.nrows(),
            jitter: self.jitter,
            repair: self.repair,
        }
    }
}

/// Why the jitter ladder failed: the last pivot, the number of attempts and the last jitter.
struct LadderFailure {
    pivot: usize,
    attempts: usize,
    jitter: f64,
}

impl Cholesky {
    /// Factorises the symmetric matrix `a` (only its lower triangle is read), adding diagonal jitter from
    /// `ladder` when a pivot is not positive. The result's [`Cholesky::repair`] is [`Repair::None`] or
    /// [`Repair::Jitter`].
    ///
    /// # Errors
    /// [`Error::Empty`] for a 0×0 matrix, [`Error::DimensionMismatch`] if `a` is not square,
    /// [`Error::NonFinite`] for NaN or infinite entries, and [`Error::NotPositiveDefinite`] (saying how far
    /// the ladder went) if every attempt fails.
    pub fn factor(a: MatRef<'_, f64>, ladder: &JitterLadder) -> Result<Self> {
        let scale = validate_square(a)?;
        let n = a.nrows();
        let mut lower = Mat::<f64>::zeros(n, n);
        match factor_with_ladder(a, ladder, scale, lower.as_mut()) {
            Ok(jitter) => Ok(Self::from_parts(
                lower,
                jitter,
                jitter_repair(jitter, scale),
            )),
            Err(failure) => Err(not_positive_definite(n, scale, &failure)),
        }
    }

    /// The full repair ladder for a matrix assembled from estimates, which need not be positive
    /// semi-definite: a plain factorisation, then the jitter `ladder`, then — only if both fail —
    /// eigenvalue clipping ([`repair_psd`] with floor `clip.floor_relative() · mean(diag A)`) followed by
    /// the plain factorisation and the ladder once more. [`Cholesky::repair`] says which step succeeded.
    ///
    /// A positive-definite matrix, or one the ladder rescues, gives exactly the factor of
    /// [`Cholesky::factor`]; clipping changes the matrix, and the factor is then that of the repaired
    /// matrix `Â`, not of `a`.
    ///
    /// # Errors
    /// As [`Cholesky::factor`]; [`Error::NotPositiveDefinite`] only if even the clipped matrix cannot be
    /// factorised (or its eigendecomposition does not converge), reporting the first ladder's attempts.
    pub fn factor_repairing(
        a: MatRef<'_, f64>,
        ladder: &JitterLadder,
        clip: &EigenvalueClip,
    ) -> Result<Self> {
        let scale = validate_square(a)?;
        let n = a.nrows();
        let mut lower = Mat::<f64>::zeros(n, n);
        let failure = match factor_with_ladder(a, ladder, scale, lower.as_mut()) {
            Ok(jitter) => {
                return Ok(Self::from_parts(
                    lower,
                    jitter,
                    jitter_repair(jitter, scale),
                ));
            }
            Err(failure) => failure,
        };
        let floor = clip.floor_relative * scale;
        let mut repaired = Mat::<f64>::zeros(n, n);
        copy_lower(a, repaired.as_mut());
        let (clipped, min_eigenvalue) = match clip_eigenvalues(repaired.as_mut(), floor) {
            Ok(outcome) => outcome,
            Err(_) => return Err(not_positive_definite(n, scale, &failure)),
        };
        match factor_with_ladder(repaired.as_ref(), ladder, scale, lower.as_mut()) {
            Ok(jitter) => Ok(Self::from_parts(
                lower,
                jitter,
                Repair::EigenvalueClip {
                    clipped,
                    floor,
                    min_eigenvalue,
                    relative_jitter: jitter / scale,
                },
            )),
            Err(second) => Err(not_positive_definite(
                n,
                scale,
                &LadderFailure {
                    attempts: failure.attempts + second.attempts,
                    ..second
                },
            )),
        }
    }

    fn from_parts(lower: Mat<f64>, jitter: f64, repair: Repair) -> Self {
        let capacity = lower.nrows();
        Self {
            lower,
            capacity,
            jitter,
            repair,
        }
    }

    /// What the factorisation from scratch had to do to the matrix. [`Cholesky::append`] keeps it: the
    /// leading block of a grown factor is still the repaired one.
    pub fn repair(&self) -> Repair {
        self.repair
    }

    /// Order of the factorised matrix.
    pub fn len(&self) -> usize {
        self.lower.nrows()
    }

    /// Always false: a factor has at least one row.
    pub fn is_empty(&self) -> bool {
        self.lower.nrows() == 0
    }

    /// The absolute diagonal jitter the factorisation needed (0 if none).
    pub fn jitter(&self) -> f64 {
        self.jitter
    }

    /// The lower-triangular factor `L`.
    pub fn lower(&self) -> MatRef<'_, f64> {
        self.lower.as_ref()
    }

    /// `log det(A + jitter·I) = 2 Σ log L_ii`.
    pub fn log_determinant(&self) -> f64 {
        2.0 * (0..self.len())
            .map(|i| self.lower[(i, i)].ln())
            .sum::<f64>()
    }

    /// Extends the factor by one row and column in O(n²): the new matrix is
    /// `[[A, b], [bᵀ, c]]` with `b = cross` and `c = diagonal`. The factor's jitter is added to `c` so that
    /// the result equals a fresh factorisation of the grown matrix with the same jitter.
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] if `cross` has the wrong length, [`Error::NonFinite`] for NaN or infinite
    /// input, and [`Error::NotPositiveDefinite`] when the new pivot is not positive; the factor is then left
    /// unchanged, and the caller may refactorise with a jitter ladder.
    pub fn append(&mut self, cross: &[f64], diagonal: f64) -> Result<()> {
        let n = self.len();
        if cross.len() != n {
            return Err(Error::DimensionMismatch {
                what: "appended covariance row",
                expected: n,
                got: cross.len(),
            });
        }
        crate::error::ensure_finite("appended covariance row", cross)?;
        crate::error::ensure_finite(
            "appended covariance diagonal",
            std::slice::from_ref(&diagonal),
        )?;

        let mut row = Mat::<f64>::from_fn(n, 1, |i, _| cross[i]);
        solve_lower_triangular_in_place(self.lower.as_ref(), row.as_mut(), Par::Seq);
        let squared_norm: f64 = (0..n).map(|i| row[(i, 0)] * row[(i, 0)]).sum();
        let pivot_squared = diagonal + self.jitter - squared_norm;
        // A pivot this small relative to the diagonal carries no correct digits (NaN fails too).
        let usable = pivot_squared > f64::EPSILON * (diagonal + self.jitter).abs();
        if !usable {
            return Err(Error::NotPositiveDefinite {
                size: n + 1,
                pivot: n,
                attempts: 1,
                jitter: self.jitter,
                relative_jitter: self.jitter / diagonal.abs().max(f64::MIN_POSITIVE),
            });
        }
        if self.capacity <= n {
            // Amortised growth: reserve room for twice as many rows, so that the O(n²) copy of a
            // reallocation happens once per doubling rather than on every append.
            self.capacity = (2 * (n + 1)).max(8);
            self.lower.reserve(self.capacity, self.capacity);
        }
        self.lower.resize_with(n + 1, n + 1, |_, _| 0.0);
        for j in 0..n {
            self.lower[(n, j)] = row[(j, 0)];
        }
        self.lower[(n, n)] = pivot_squared.sqrt();
        Ok(())
    }

    /// Solves `L x = b` in place for every column of `b`.
    pub fn solve_lower_in_place(&self, b: MatMut<'_, f64>) {
        solve_lower_triangular_in_place(self.lower.as_ref(), b, Par::Seq);
    }

    /// Solves `(A + jitter·I) x = b` in place for every column of `b`, by two triangular solves.
    pub fn solve_in_place(&self, mut b: MatMut<'_, f64>) {
        solve_lower_triangular_in_place(self.lower.as_ref(), b.rb_mut(), Par::Seq);
        solve_upper_triangular_in_place(self.lower.transpose(), b, Par::Seq);
    }

    /// `(A + jitter·I)⁻¹`, both triangles: the inverse of `L` and the triangular product `L⁻ᵀL⁻¹`
    /// (faer's, `2n³/3` operations), about twice as fast as two triangular solves against the identity
    /// from n = 200 on (`cargo bench --bench gp -- gp_gradient_evaluation`; figures in docs/gp.md).
    pub fn inverse(&self) -> Mat<f64> {
        let n = self.len();
        let mut out = Mat::<f64>::zeros(n, n);
        let mut buffer = faer::dyn_stack::MemBuffer::new(
            faer::linalg::cholesky::llt::inverse::inverse_scratch::<f64>(n, Par::Seq),
        );
        faer::linalg::cholesky::llt::inverse::inverse(
            out.as_mut(),
            self.lower.as_ref(),
            Par::Seq,
            faer::dyn_stack::MemStack::new(&mut buffer),
        );
        // faer writes the lower triangle.
        for j in 0..n {
            for i in 0..j {
                out[(i, j)] = out[(j, i)];
            }
        }
        out
    }

    /// Solves `(A + jitter·I) x = b` for one right-hand side.
    pub fn solve_vec(&self, b: &[f64]) -> Vec<f64> {
        let mut x = Mat::<f64>::from_fn(b.len(), 1, |i, _| b[i]);
        self.solve_in_place(x.as_mut());
        x.col_as_slice(0).to_vec()
    }
}

/// Checks that `a` is non-empty, square and finite (lower triangle); returns the jitter scale, the mean
/// diagonal (1 if that is not positive).
fn validate_square(a: MatRef<'_, f64>) -> Result<f64> {
    let n = a.nrows();
    if n == 0 {
        return Err(Error::Empty {
            what: "covariance matrix",
        });
    }
    if a.ncols() != n {
        return Err(Error::DimensionMismatch {
            what: "covariance matrix columns",
            expected: n,
            got: a.ncols(),
        });
    }
    for j in 0..n {
        for i in j..n {
            let v = a[(i, j)];
            if !v.is_finite() {
                return Err(Error::NonFinite {
                    what: "covariance matrix",
                    index: i + j * n,
                    value: v,
                });
            }
        }
    }
    let mean_diag = (0..n).map(|i| a[(i, i)]).sum::<f64>() / n as f64;
    Ok(if mean_diag > 0.0 { mean_diag } else { 1.0 })
}

/// Factorises `a + jitter·I` into `lower`, climbing the ladder from jitter 0; returns the jitter used.
fn factor_with_ladder(
    a: MatRef<'_, f64>,
    ladder: &JitterLadder,
    scale: f64,
    mut lower: MatMut<'_, f64>,
) -> Result<f64, LadderFailure> {
    let n = a.nrows();
    let mut failure = LadderFailure {
        pivot: 0,
        attempts: 0,
        jitter: 0.0,
    };
    for relative in std::iter::once(0.0).chain(ladder.steps()) {
        failure.attempts += 1;
        let jitter = relative * scale;
        failure.jitter = jitter;
        copy_lower(a, lower.rb_mut());
        for i in 0..n {
            lower[(i, i)] += jitter;
        }
        match factor_in_place(lower.rb_mut()) {
            Ok(()) => return Ok(jitter),
            Err(pivot) => failure.pivot = pivot,
        }
    }
    Err(failure)
}

fn jitter_repair(jitter: f64, scale: f64) -> Repair {
    if jitter > 0.0 {
        Repair::Jitter {
            relative: jitter / scale,
        }
    } else {
        Repair::None
    }
}

fn not_positive_definite(size: usize, scale: f64, failure: &LadderFailure) -> Error {
    Error::NotPositiveDefinite {
        size,
        pivot: failure.pivot,
        attempts: failure.attempts,
        jitter: failure.jitter,
        relative_jitter: failure.jitter / scale,
    }
}

/// Makes a symmetric matrix positive semi-definite by clipping its eigenvalues from below at `floor`
/// (≥ 0) and reassembling `U diag(max(λ, floor)) Uᵀ`; returns how many eigenvalues were clipped (0 leaves
/// the matrix untouched, bit for bit).
///
/// Only the lower triangle is read; on success with clipping, both triangles are written. Of all
/// symmetric matrices with eigenvalues ≥ `floor` the result is the nearest to the input in the
/// Frobenius norm. [`Cholesky::factor_repairing`] uses it as the last step of its repair ladder.
///
/// # Errors
/// [`Error::DimensionMismatch`] for a non-square matrix, [`Error::NonFinite`] for a non-finite entry,
/// [`Error::InvalidParameter`] for a negative or non-finite floor or when the eigendecomposition fails
/// to converge.
pub fn repair_psd(matrix: MatMut<'_, f64>, floor: f64) -> Result<usize> {
    let n = matrix.nrows();
    crate::error::ensure_len("matrix to repair (must be square)", n, matrix.ncols())?;
    if !(floor.is_finite() && floor >= 0.0) {
        return Err(Error::InvalidParameter {
            name: "floor",
            value: floor,
            reason: "must be finite and ≥ 0",
        });
    }
    for j in 0..n {
        for i in j..n {
            let v = matrix[(i, j)];
            if !v.is_finite() {
                return Err(Error::NonFinite {
                    what: "matrix to repair",
                    index: i + j * n,
                    value: v,
                });
            }
        }
    }
    clip_eigenvalues(matrix, floor).map(|(clipped, _)| clipped)
}

/// The eigenvalues λ of the symmetric `matrix` (its lower triangle is read, and overwritten) and the
/// coordinates `Uᵀv` of `v` in its eigenvector basis (`matrix = U diag(λ) Uᵀ`), in matching but no
/// particular order, without forming U.
///
/// What the spectral marginal likelihood needs of a Gram matrix, at a third of the cost of a full
/// eigendecomposition (n = 200: 1.5 ms against 4 ms on a 2-core EPYC): faer's Householder
/// tridiagonalisation `matrix = Q T Qᵀ` (O(n³), the only cubic step), `Qᵀv` by its reflections (O(n²)),
/// then the implicit QL algorithm with Wilkinson shifts on T (EISPACK's `tql2`, as in Numerical Recipes'
/// `tqli`), whose plane rotations are applied to the one row vector `(Qᵀv)ᵀ` instead of to an n × n
/// eigenvector matrix (O(n²) in all). Both steps are backward stable, like a full eigendecomposition.
/// Sequential, so the same bits at any thread count.
///
/// # Errors
/// [`Error::InvalidParameter`] when an entry of the matrix or of `v` is not finite, or the QL iteration
/// does not converge (more than 60 sweeps for one eigenvalue; a handful suffice in practice).
pub(crate) fn eigenvalues_and_coordinates(
    mut matrix: MatMut<'_, f64>,
    v: &[f64],
) -> Result<(Vec<f64>, Vec<f64>)> {
    use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
    use faer::linalg::evd::tridiag::{tridiag_in_place, tridiag_in_place_scratch};
    use faer::linalg::householder::{
        apply_block_householder_sequence_transpose_on_the_left_in_place_scratch as apply_scratch,
        apply_block_householder_sequence_transpose_on_the_left_in_place_with_conj as apply,
    };
    let n = matrix.nrows();
    debug_assert!(matrix.ncols() == n && v.len() == n);
    let mut coordinates = v.to_vec();
    if n <= 1 {
        return Ok(((0..n).map(|i| matrix[(i, i)]).collect(), coordinates));
    }
    // Reflections of block size 1: T's computation is the same, and Qᵀv is n − 1 reflections.
    let mut householder = Mat::<f64>::zeros(1, n - 1);
    let mut buffer = MemBuffer::new(StackReq::any_of(&[
        tridiag_in_place_scratch::<f64>(n, Par::Seq, Default::default()),
        apply_scratch::<f64>(n - 1, 1, 1),
    ]));
    let stack = MemStack::new(&mut buffer);
    tridiag_in_place(
        matrix.rb_mut(),
        householder.as_mut(),
        Par::Seq,
        stack,
        Default::default(),
    );
    {
        let mut rest = faer::MatMut::from_column_major_slice_mut(&mut coordinates[1..], n - 1, 1);
        apply(
            matrix.as_ref().submatrix(1, 0, n - 1, n - 1),
            householder.as_ref(),
            faer::Conj::No,
            rest.rb_mut(),
            Par::Seq,
            stack,
        );
    }
    let mut diagonal: Vec<f64> = (0..n).map(|i| matrix[(i, i)]).collect();
    let mut off: Vec<f64> = (0..n)
        .map(|i| if i + 1 < n { matrix[(i + 1, i)] } else { 0.0 })
        .collect();
    implicit_ql(&mut diagonal, &mut off, &mut coordinates)?;
    // A non-finite entry of the matrix or of v ends here, not as a NaN likelihood.
    if let Some(&bad) = diagonal.iter().chain(&coordinates).find(|x| !x.is_finite()) {
        return Err(Error::InvalidParameter {
            name: "symmetric matrix",
            value: bad,
            reason: "its eigenvalues or coordinates are not finite (a non-finite entry)",
        });
    }
    Ok((diagonal, coordinates))
}

/// The implicit QL algorithm on the symmetric tridiagonal matrix with diagonal `d` and subdiagonal `e`
/// (`e[i]` couples i and i + 1; `e[n − 1]` is unused): `d` becomes its eigenvalues, and `y`, a row
/// vector, is multiplied on the right by every plane rotation, so that it ends as `yᵀV` for the
/// eigenvector matrix V.
fn implicit_ql(d: &mut [f64], e: &mut [f64], y: &mut [f64]) -> Result<()> {
    const MAX_SWEEPS: usize = 60;
    let n = d.len();
    let failed = |value: f64| Error::InvalidParameter {
        name: "tridiagonal matrix",
        value,
        reason: "the implicit QL iteration did not converge",
    };
    // The largest |d| + |e| seen so far: an entry below ε times it is negligible (EISPACK's `tql2`
    // criterion, as in JAMA). A test relative to the two neighbouring diagonal entries alone can stall
    // forever on a cluster of eigenvalues at rounding level, which Gram matrices have.
    let mut scale = 0.0f64;
    for l in 0..n {
        scale = scale.max(d[l].abs() + e[l].abs());
        let mut sweeps = 0;
        loop {
            // The first negligible subdiagonal entry at or after l splits the matrix.
            let mut m = l;
            while m + 1 < n && e[m].abs() > f64::EPSILON * scale {
                m += 1;
            }
            if m == l {
                break;
            }
            sweeps += 1;
            if sweeps > MAX_SWEEPS || !d[l].is_finite() {
                return Err(failed(d[l]));
            }
            // Wilkinson's shift from the leading 2 × 2 block.
            let mut g = (d[l + 1] - d[l]) / (2.0 * e[l]);
            let mut r = g.hypot(1.0);
            g = d[m] - d[l] + e[l] / (g + r.copysign(g));
            let (mut s, mut c, mut p) = (1.0f64, 1.0f64, 0.0f64);
            let mut deflated = false;
            for i in (l..m).rev() {
                let f = s * e[i];
                let b = c * e[i];
                r = f.hypot(g);
                e[i + 1] = r;
                if r == 0.0 {
                    // Underflow: the rotation is the identity; deflate and sweep again.
                    d[i + 1] -= p;
                    e[m] = 0.0;
                    deflated = true;
                    break;
                }
                s = f / r;
                c = g / r;
                g = d[i + 1] - p;
                r = (d[i] - g) * s + 2.0 * c * b;
                p = s * r;
                d[i + 1] = g + p;
                g = c * r - b;
                let (yi, yn) = (y[i], y[i + 1]);
                y[i + 1] = s * yi + c * yn;
                y[i] = c * yi - s * yn;
            }
            if deflated {
                continue;
            }
            d[l] -= p;
            e[l] = g;
            e[m] = 0.0;
        }
    }
    Ok(())
}

/// [`repair_psd`] on a validated square finite matrix; also returns the smallest eigenvalue.
fn clip_eigenvalues(mut matrix: MatMut<'_, f64>, floor: f64) -> Result<(usize, f64)> {
    let n = matrix.nrows();
    let sym = Mat::from_fn(n, n, |i, j| {
        if i >= j {
            matrix[(i, j)]
        } else {
            matrix[(j, i)]
        }
    });
    let evd = sym
        .self_adjoint_eigen(Side::Lower)
        .map_err(|_| Error::InvalidParameter {
            name: "matrix to repair",
            value: n as f64,
            reason: "the self-adjoint eigendecomposition did not converge",
        })?;
    let u = evd.U();
    let s = evd.S();
    let values: Vec<f64> = (0..n).map(|i| s[i]).collect();
    let min_eigenvalue = values.iter().copied().fold(f64::INFINITY, f64::min);
    let clipped = values.iter().filter(|&&v| v < floor).count();
    if clipped == 0 {
        return Ok((0, min_eigenvalue));
    }
    // Â = U max(Λ, floor) Uᵀ = A + U_c (floor − Λ_c) U_cᵀ over the clipped columns c only: a rank-k
    // product (O(n²k), one matrix multiply) instead of reassembling all n columns (O(n³)), and A's own
    // entries stay exact where the correction is small.
    let mut lifted = Mat::<f64>::zeros(n, clipped);
    let mut scaled = Mat::<f64>::zeros(n, clipped);
    for (column, c) in (0..n).filter(|&c| values[c] < floor).enumerate() {
        let lift = floor - values[c];
        for i in 0..n {
            lifted[(i, column)] = u[(i, c)];
            scaled[(i, column)] = u[(i, c)] * lift;
        }
    }
    let mut correction = Mat::<f64>::zeros(n, n);
    faer::linalg::matmul::matmul(
        correction.as_mut(),
        faer::Accum::Replace,
        lifted.as_ref(),
        scaled.transpose(),
        1.0,
        Par::Seq,
    );
    for j in 0..n {
        for i in j..n {
            let v = sym[(i, j)] + 0.5 * (correction[(i, j)] + correction[(j, i)]);
            matrix[(i, j)] = v;
            matrix[(j, i)] = v;
        }
    }
    Ok((clipped, min_eigenvalue))
}

/// Copies the lower triangle of `src` into `dst` and zeroes the strict upper triangle.
///
/// Column by column as slices when both are column-major (they are here: owned `Mat`s), so that each
/// column is one `fill` and one `memcpy`: the ladder copies the matrix before every attempt, and an
/// attempt that fails early costs less than an indexed, bounds-checked copy (which drew 16 % of a
/// `--fit-alpha` run's profile samples).
fn copy_lower(src: MatRef<'_, f64>, mut dst: MatMut<'_, f64>) {
    let n = src.nrows();
    for j in 0..n {
        let from = src.col(j);
        let mut to = dst.rb_mut().col_mut(j);
        if let (Some(from), Some(to)) =
            (from.try_as_col_major(), to.rb_mut().try_as_col_major_mut())
        {
            let (from, to) = (from.as_slice(), to.as_slice_mut());
            to[..j].fill(0.0);
            to[j..].copy_from_slice(&from[j..]);
            continue;
        }
        for i in 0..n {
            to[i] = if i >= j { from[i] } else { 0.0 };
        }
    }
}

/// Factorises in place (lower triangle) and zeroes the strict upper triangle, which faer uses as
/// workspace. Returns the index of the first non-positive pivot on failure.
fn factor_in_place(mut a: MatMut<'_, f64>) -> Result<(), usize> {
    let n = a.nrows();
    let mut buffer = faer::dyn_stack::MemBuffer::new(
        faer::linalg::cholesky::llt::factor::cholesky_in_place_scratch::<f64>(
            n,
            Par::Seq,
            Default::default(),
        ),
    );
    let stack = faer::dyn_stack::MemStack::new(&mut buffer);
    match cholesky_in_place(
        a.rb_mut(),
        LltRegularization::default(),
        Par::Seq,
        stack,
        Default::default(),
    ) {
        Ok(_) => {
            for j in 1..n {
                for i in 0..j {
                    a[(i, j)] = 0.0;
                }
            }
            Ok(())
        }
        Err(LltError::NonPositivePivot { index }) => Err(index),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `eigenvalues_and_coordinates` against faer's full eigendecomposition (`self_adjoint_eigen`, faer
    /// 0.24), through what the spectral likelihood uses: the sorted eigenvalues, and the quadratic forms
    /// `vᵀ(A + μI)⁻¹v = Σ cᵢ²/(λᵢ + μ)` for several μ, which are well defined however the eigenvectors of
    /// a repeated eigenvalue are chosen. Matrices: Gram matrices of a squared-exponential kernel (smooth,
    /// eigenvalues spread over 16 decades, many at rounding level), random symmetric indefinite ones, a
    /// diagonal one, and the identity (every eigenvalue repeated). Tolerances: 1e-12 relative to the
    /// largest eigenvalue for the eigenvalues, and for the forms the backward-error bound below; a wrong
    /// rotation is off by O(1) in a form, far outside either.
    #[test]
    fn eigenvalues_and_coordinates_match_a_full_eigendecomposition() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_pcg::Pcg64::seed_from_u64(5);
        let mut cases: Vec<Mat<f64>> = Vec::new();
        for n in [1usize, 2, 3, 7, 40, 130, 200] {
            let x: Vec<f64> = (0..n).map(|_| rng.random_range(0.0..10.0)).collect();
            cases.push(Mat::from_fn(n, n, |i, j| {
                (-0.5 * (x[i] - x[j]).powi(2)).exp()
            }));
            let b = Mat::<f64>::from_fn(n, n, |_, _| rng.random_range(-1.0..1.0));
            cases.push(Mat::from_fn(n, n, |i, j| b[(i, j)] + b[(j, i)]));
        }
        cases.push(Mat::from_fn(5, 5, |i, j| {
            if i == j { i as f64 - 2.0 } else { 0.0 }
        }));
        cases.push(Mat::identity(50, 50));
        for bad in [f64::NAN, f64::INFINITY] {
            let mut a = Mat::<f64>::identity(6, 6);
            a[(4, 1)] = bad;
            let got = eigenvalues_and_coordinates(a.as_mut(), &[1.0; 6]);
            assert!(
                matches!(got, Err(Error::InvalidParameter { .. })),
                "{bad}: {got:?}"
            );
        }
        for a in cases {
            let n = a.nrows();
            let v: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
            let mut work = a.clone();
            let (mut lambda, c) =
                eigenvalues_and_coordinates(work.as_mut(), &v).expect("converges");
            let evd = a.self_adjoint_eigen(Side::Lower).expect("faer converges");
            let (u, reference) = (evd.U(), evd.S().column_vector());
            let size = (0..n)
                .map(|i| reference[i].abs())
                .fold(0.0, f64::max)
                .max(1e-300);
            let mut pairs: Vec<(f64, f64)> =
                lambda.iter().copied().zip(c.iter().copied()).collect();
            lambda.sort_by(f64::total_cmp);
            for i in 0..n {
                assert!(
                    (lambda[i] - reference[i]).abs() <= 1e-12 * size,
                    "n = {n}: eigenvalue {i}: {} vs {}",
                    lambda[i],
                    reference[i]
                );
            }
            let projected: Vec<f64> = (0..n)
                .map(|j| (0..n).map(|i| u[(i, j)] * v[i]).sum())
                .collect();
            pairs.sort_by(|p, q| p.0.total_cmp(&q.0));
            let norm2: f64 = v.iter().map(|x| x * x).sum();
            for mu in [1e-3, 1e-1, 1.0, 10.0] {
                // Shift past the most negative eigenvalue, so that every term is positive.
                let shift = mu * size + (-reference[0]).max(0.0);
                let ours: f64 = pairs.iter().map(|(l, c)| c * c / (l + shift)).sum();
                let theirs: f64 = (0..n)
                    .map(|i| projected[i].powi(2) / (reference[i] + shift))
                    .sum();
                // Each result is exact for a matrix within c·n·ε·‖A‖ of A (c = 10 is generous), and the
                // form's derivative along A is −(A + sI)⁻¹vvᵀ(A + sI)⁻¹, of norm ≤ ‖v‖²/gap².
                let gap = mu * size; // the smallest λ + shift
                let tol = 10.0 * n as f64 * f64::EPSILON * size * norm2 / (gap * gap);
                assert!(
                    (ours - theirs).abs() <= tol,
                    "n = {n}, μ = {mu}: {ours} vs {theirs} (tolerance {tol:e})"
                );
            }
        }
    }

    /// A well-conditioned SPD matrix: B Bᵀ + n I with deterministic pseudo-random B.
    fn spd(n: usize) -> Mat<f64> {
        let b = Mat::<f64>::from_fn(n, n, |i, j| ((i * 7 + j * 13) % 11) as f64 / 11.0 - 0.5);
        let mut a = &b * b.transpose();
        for i in 0..n {
            a[(i, i)] += n as f64;
        }
        a
    }

    fn max_abs_diff(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> f64 {
        let mut m = 0.0_f64;
        for j in 0..a.ncols() {
            for i in 0..a.nrows() {
                m = m.max((a[(i, j)] - b[(i, j)]).abs());
            }
        }
        m
    }

    #[test]
    fn factor_reconstructs_matrix() {
        let a = spd(30);
        let chol = Cholesky::factor(a.as_ref(), &JitterLadder::default()).expect("spd");
        assert!(
            chol.jitter() <= 0.0,
            "a well-conditioned matrix needs no jitter"
        );
        let rebuilt = chol.lower() * chol.lower().transpose();
        // Backward error of Cholesky is O(n ε ‖A‖).
        assert!(max_abs_diff(rebuilt.as_ref(), a.as_ref()) < 30.0 * f64::EPSILON * 60.0);
    }

    #[test]
    fn inverse_is_symmetric_and_inverts() {
        for n in [30, 400] {
            let a = spd(n);
            let chol = Cholesky::factor(a.as_ref(), &JitterLadder::default()).expect("spd");
            let inverse = chol.inverse();
            // A well-conditioned A (condition number ~2): A·A⁻¹ is the identity to a few n ε.
            let product = &a * &inverse;
            let identity = Mat::<f64>::identity(n, n);
            let error = max_abs_diff(product.as_ref(), identity.as_ref());
            assert!(error < 1e-12, "n = {n}: {error}");
            // Symmetric exactly: the upper triangle mirrors the lower.
            let mirrored = (0..n)
                .all(|j| (0..j).all(|i| inverse[(i, j)].to_bits() == inverse[(j, i)].to_bits()));
            assert!(mirrored, "n = {n}");
        }
    }

    #[test]
    fn append_equals_fresh_factorisation() {
        let n = 40;
        let a = spd(n);
        let head = a.as_ref().submatrix(0, 0, 10, 10).to_owned();
        let mut chol = Cholesky::factor(head.as_ref(), &JitterLadder::default()).expect("spd");
        for k in 10..n {
            let cross: Vec<f64> = (0..k).map(|j| a[(k, j)]).collect();
            chol.append(&cross, a[(k, k)]).expect("spd");
        }
        let fresh = Cholesky::factor(a.as_ref(), &JitterLadder::default()).expect("spd");
        // Both are backward stable factorisations of the same matrix with condition number ~2, so their
        // factors agree to a small multiple of n ε.
        assert!(max_abs_diff(chol.lower(), fresh.lower()) < 1e-13);
        assert!((chol.log_determinant() - fresh.log_determinant()).abs() < 1e-12);
    }

    #[test]
    fn jitter_ladder_rescues_singular_matrix() {
        // Rank-one matrix: singular, so the jitter-free attempt fails and the ladder must step in.
        let n = 5;
        let a = Mat::<f64>::from_fn(n, n, |_, _| 1.0);
        let chol = Cholesky::factor(a.as_ref(), &JitterLadder::default()).expect("jitter helps");
        assert!(chol.jitter() > 0.0 && chol.jitter() <= 1e-4);
    }

    #[test]
    fn indefinite_matrix_reports_how_far_the_ladder_went() {
        let mut a = Mat::<f64>::identity(3, 3);
        a[(2, 2)] = -1.0;
        match Cholesky::factor(a.as_ref(), &JitterLadder::default()) {
            Err(Error::NotPositiveDefinite {
                size,
                pivot,
                attempts,
                relative_jitter,
                ..
            }) => {
                assert_eq!((size, pivot, attempts), (3, 2, 10));
                assert!((relative_jitter - 1e-4).abs() < 1e-12);
            }
            other => panic!("expected NotPositiveDefinite, got {other:?}"),
        }
    }

    #[test]
    fn solve_matches_matrix_product() {
        let a = spd(20);
        let chol = Cholesky::factor(a.as_ref(), &JitterLadder::default()).expect("spd");
        let x_true: Vec<f64> = (0..20).map(|i| (i as f64).sin()).collect();
        let b: Vec<f64> = (0..20)
            .map(|i| (0..20).map(|j| a[(i, j)] * x_true[j]).sum())
            .collect();
        let x = chol.solve_vec(&b);
        for (xi, ti) in x.iter().zip(&x_true) {
            assert!((xi - ti).abs() < 1e-12);
        }
    }

    #[test]
    fn append_rejects_dependent_row_and_keeps_factor() {
        let a = Mat::<f64>::identity(2, 2);
        let mut chol = Cholesky::factor(a.as_ref(), &JitterLadder::none()).expect("spd");
        // [1 0 1; 0 1 0; 1 0 1] is singular.
        assert!(matches!(
            chol.append(&[1.0, 0.0], 1.0),
            Err(Error::NotPositiveDefinite { .. })
        ));
        assert_eq!(chol.len(), 2);
        assert!(matches!(
            chol.append(&[1.0], 1.0),
            Err(Error::DimensionMismatch { .. })
        ));
        assert!(matches!(
            chol.append(&[f64::NAN, 0.0], 1.0),
            Err(Error::NonFinite { .. })
        ));
    }

    #[test]
    fn repairing_leaves_a_pd_matrix_alone() {
        let a = spd(12);
        let plain = Cholesky::factor(a.as_ref(), &JitterLadder::default()).expect("spd");
        let repaired = Cholesky::factor_repairing(
            a.as_ref(),
            &JitterLadder::default(),
            &EigenvalueClip::default(),
        )
        .expect("spd");
        assert_eq!(repaired.repair(), Repair::None);
        assert_eq!(plain.lower(), repaired.lower());
        let mut b = a.clone();
        assert_eq!(repair_psd(b.as_mut(), 0.0).expect("ok"), 0);
        assert_eq!(a, b, "a PSD matrix is not modified, bit for bit");
        // A singular matrix is a jitter repair, exactly as `factor` does it.
        let ones = Mat::<f64>::from_fn(4, 4, |_, _| 1.0);
        let j = Cholesky::factor_repairing(
            ones.as_ref(),
            &JitterLadder::default(),
            &EigenvalueClip::default(),
        )
        .expect("jitter");
        assert!(matches!(j.repair(), Repair::Jitter { relative } if relative > 0.0));
        let f = Cholesky::factor(ones.as_ref(), &JitterLadder::default()).expect("jitter");
        assert_eq!(f.repair(), j.repair());
        assert_eq!(f.lower(), j.lower());
    }

    #[test]
    fn indefinite_matrix_is_clipped_and_reported() {
        // diag(1, 1, −1): mean diagonal 1/3, floor 1e-8/3.
        let mut a = Mat::<f64>::identity(3, 3);
        a[(2, 2)] = -1.0;
        let chol = Cholesky::factor_repairing(
            a.as_ref(),
            &JitterLadder::default(),
            &EigenvalueClip::default(),
        )
        .expect("clipping repairs it");
        let floor = 1e-8 / 3.0;
        match chol.repair() {
            Repair::EigenvalueClip {
                clipped,
                floor: f,
                min_eigenvalue,
                relative_jitter,
            } => {
                assert_eq!(clipped, 1);
                assert!((f - floor).abs() < 1e-22);
                assert!((min_eigenvalue + 1.0).abs() < 1e-15);
                assert!(relative_jitter <= 0.0);
            }
            other => panic!("expected a clip, got {other:?}"),
        }
        let rebuilt = chol.lower() * chol.lower().transpose();
        let mut expected = Mat::<f64>::identity(3, 3);
        expected[(2, 2)] = floor;
        assert!(max_abs_diff(rebuilt.as_ref(), expected.as_ref()) < 1e-15);

        // The fast path keeps the repaired factor when the new pivot is positive: the new matrix is
        // [[Â, b], [bᵀ, c]].
        let mut grown = chol.clone();
        grown.append(&[0.5, 0.0, 0.0], 1.0).expect("positive pivot");
        assert!(matches!(grown.repair(), Repair::EigenvalueClip { .. }));
        let rebuilt = grown.lower() * grown.lower().transpose();
        assert!((rebuilt[(3, 0)] - 0.5).abs() < 1e-15 && (rebuilt[(3, 3)] - 1.0).abs() < 1e-15);
        assert!((rebuilt[(2, 2)] - floor).abs() < 1e-15);
        // A row along the clipped direction makes the pivot negative: the factor is left unchanged.
        assert!(matches!(
            grown.append(&[0.0, 0.0, 0.5, 0.0], 1.0),
            Err(Error::NotPositiveDefinite { .. })
        ));
        assert_eq!(grown.len(), 4);
    }

    #[test]
    fn repairing_rejects_non_finite_and_malformed_input() {
        let (ladder, clip) = (JitterLadder::default(), EigenvalueClip::default());
        let mut a = Mat::<f64>::identity(3, 3);
        a[(2, 1)] = f64::NAN;
        assert!(matches!(
            Cholesky::factor_repairing(a.as_ref(), &ladder, &clip),
            Err(Error::NonFinite { index: 5, .. })
        ));
        a[(2, 1)] = f64::NEG_INFINITY;
        assert!(matches!(
            Cholesky::factor_repairing(a.as_ref(), &ladder, &clip),
            Err(Error::NonFinite { .. })
        ));
        assert!(matches!(
            Cholesky::factor_repairing(Mat::<f64>::zeros(0, 0).as_ref(), &ladder, &clip),
            Err(Error::Empty { .. })
        ));
        assert!(matches!(
            Cholesky::factor_repairing(Mat::<f64>::zeros(2, 3).as_ref(), &ladder, &clip),
            Err(Error::DimensionMismatch { .. })
        ));
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(EigenvalueClip::new(bad).is_err());
        }
        assert!(EigenvalueClip::new(1e-6).is_ok());
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(128))]

        /// Any finite symmetric matrix is factorised by the repair ladder, and `L Lᵀ` is the input (no
        /// repair), the input plus the reported jitter, or the eigenvalue-clipped input (`repair_psd` at the
        /// reported floor) plus the reported jitter, within rounding; `L Lᵀ` is PSD by construction.
        #[test]
        fn repaired_factor_reconstructs_the_clipped_matrix(
            n in 1usize..8,
            entries in proptest::collection::vec(-1.0..1.0f64, 64),
            shift in -1.0..2.0f64,
        ) {
            let a = Mat::<f64>::from_fn(n, n, |i, j| {
                entries[i.max(j) * 8 + i.min(j)] + if i == j { shift } else { 0.0 }
            });
            let chol = Cholesky::factor_repairing(
                a.as_ref(),
                &JitterLadder::default(),
                &EigenvalueClip::default(),
            )
            .expect("finite symmetric matrices are always repairable");
            let mean_diag = (0..n).map(|i| a[(i, i)]).sum::<f64>() / n as f64;
            let scale = if mean_diag > 0.0 { mean_diag } else { 1.0 };
            let mut expected = a.clone();
            let jitter = match chol.repair() {
                Repair::None => 0.0,
                Repair::Jitter { relative } => relative * scale,
                Repair::EigenvalueClip { clipped, floor, min_eigenvalue, relative_jitter } => {
                    proptest::prop_assert!(clipped >= 1 && min_eigenvalue < floor);
                    proptest::prop_assert!((floor - 1e-8 * scale).abs() <= 1e-20 * scale);
                    let count = repair_psd(expected.as_mut(), floor).expect("finite");
                    proptest::prop_assert_eq!(count, clipped);
                    relative_jitter * scale
                }
            };
            proptest::prop_assert!((jitter - chol.jitter()).abs() <= 1e-15 * scale);
            for i in 0..n {
                expected[(i, i)] += jitter;
            }
            let rebuilt = chol.lower() * chol.lower().transpose();
            let norm = (0..n).flat_map(|j| (0..n).map(move |i| (i, j))).fold(0.0_f64, |m, (i, j)| m.max(a[(i, j)].abs()));
            let diff = max_abs_diff(rebuilt.as_ref(), expected.as_ref());
            proptest::prop_assert!(diff <= 1e-12 * (1.0 + norm), "diff {} repair {:?}", diff, chol.repair());
            proptest::prop_assert!(chol.log_determinant().is_finite());
        }
    }
}
