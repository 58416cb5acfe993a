"""numpy's float32 cos and sin on chosen arguments, for bbk-envs' numpy_float32 test.

Run from the repository root, on an x86-64 CPU with FMA3 (numpy's SIMD path; see
crates/bbk-envs/src/classic/numpy_float32.rs):

    python3 crates/bbk-envs/tests/data/numpy_float32/make_reference.py

It writes reference.txt beside this script: a header line with the numpy version and the CPU features
numpy dispatched to, then one line per argument, `x cos(x) sin(x)`, each the hex of its float32 bits.

The arguments are, in groups of 1 000 drawn from a fixed numpy generator:
- uniform on [-0.1, 0.1] (Acrobot's start states);
- on [-0.1, 0.1], where numpy's cos is not the correctly rounded one (the float64 cos rounded to float32);
- the same for sin;
- uniform on [-100, 100] and on [-1e5, 1e5] (every quadrant; Cody-Waite's range ends at 71 476 for cos);
- 500 beyond Cody-Waite's range (numpy calls the C library there);
- 1 750 where x·2/π is close to a half-integer (the quadrant's rounding decides);
and a few special values: signed zeros, subnormals, the range bounds and their neighbours, infinities
and NaN.
"""

import pathlib

import numpy as np

rng = np.random.default_rng(20261218)
f32 = np.float32


def correctly_rounded(f, x):
    return f(x.astype(np.float64)).astype(f32)


def not_correctly_rounded(f, count):
    found = []
    while sum(len(a) for a in found) < count:
        x = rng.uniform(-0.1, 0.1, 10**7).astype(f32)
        found.append(x[f(x) != correctly_rounded(f, x)])
    return np.concatenate(found)[:count]


def neighbours(v):
    v = f32(v)
    return [np.nextafter(v, f32(-np.inf)), v, np.nextafter(v, f32(np.inf))]


special = [0.0, -0.0, 1e-45, -1e-45, 1e-38, 3.4e38, -3.4e38, np.inf, -np.inf, np.nan, np.pi / 4, np.pi]
for bound in (71476.0625, 117435.992):
    special += neighbours(bound) + neighbours(-bound)
groups = [
    rng.uniform(-0.1, 0.1, 1000).astype(f32),
    not_correctly_rounded(np.cos, 1000),
    not_correctly_rounded(np.sin, 1000),
    rng.uniform(-100, 100, 1000).astype(f32),
    rng.uniform(-1e5, 1e5, 1000).astype(f32),
    (rng.uniform(1e5, 1e7, 500) * rng.choice([-1, 1], 500)).astype(f32),
    np.array(special, dtype=f32),
]
# Where x·2/π lies near a half-integer, the rounding of the quadrant decides which branch of the
# reduction runs, and only a fused x·2/π + 1.5·2^23 (GCC contracts numpy's product and sum) gets it
# right: each nearest float32 to (k + 1/2)·π/2 and its three neighbours on either side.
k = rng.integers(-45000, 45000, 250)
centres = ((k + 0.5) * np.pi / 2).astype(f32)
groups.append(np.concatenate([centres.view(np.int32) + d for d in range(-3, 4)]).view(f32))
x = np.concatenate(groups)
with np.errstate(invalid="ignore"):  # cos and sin of ±inf are NaN
    cos, sin = np.cos(x), np.sin(x)
assert cos.dtype == sin.dtype == f32

features = [name for name, found in np._core._multiarray_umath.__cpu_features__.items() if found]
assert "FMA3" in features, "numpy takes its SIMD path only with FMA3"
bits = lambda a: [format(v, "08x") for v in a.view(np.uint32)]
lines = [f"# numpy {np.__version__}; CPU features: {' '.join(features)}"]
lines += [" ".join(t) for t in zip(bits(x), bits(cos), bits(sin))]
path = pathlib.Path(__file__).with_name("reference.txt")
path.write_text("\n".join(lines) + "\n")
print(f"wrote {path}: {len(x)} arguments")
