"""Degree-11 polynomial for e^r on |r| <= ln2/2 with c0 = c1 = 1 exactly: Chebyshev fit (mpmath chebyfit, 40
digits) of g(r) = (e^r - 1 - r)/r^2, degree 9; prints the coefficients rounded to f64 and the worst relative
error of the rounded polynomial (exact arithmetic) over 20001 points."""
import mpmath as mp
mp.mp.dps = 40
a = mp.log(2) / 2
g = lambda r: (mp.exp(r) - 1 - r) / r**2 if r != 0 else mp.mpf(1) / 2
poly = mp.chebyfit(g, [-a, a], 10)
coeffs = [mp.mpf(1), mp.mpf(1)] + list(reversed(poly))
cd = [float(c) for c in coeffs]
worst = max(abs(sum(mp.mpf(c) * mp.mpf(r)**j for j, c in enumerate(cd)) / mp.exp(r) - 1)
            for r in [-a + 2 * a * mp.mpf(i) / 20000 for i in range(20001)])
print('mpmath', mp.__version__, 'worst relative error', mp.nstr(worst, 3))
for c in cd:
    print(repr(c))
