"""Paired episodes-to-first-solve for the refit-policy candidates: `python3 analyse.py OUT_DIR/runs`
(the runs of run.sh).

An unsolved run counts as budget + 1 episodes. Per domain and kernel: runs solved, median episodes,
mean paired difference (candidate − default) with a 95 % bootstrap interval (4000 resamples of the
seeds, numpy-free so it runs anywhere), the exact sign-flip test's two-sided p (all 2^n sign patterns)
Holm-adjusted over the rows, distinct episode sequences up to the first solve, and total seconds."""
import csv, itertools, json, os, random, sys, collections

runs = sys.argv[1]
res = collections.defaultdict(dict)
for d in sorted(os.listdir(runs)):
    if not os.path.exists(f"{runs}/{d}/summary.json"):
        continue
    env, kernel, variant, seed = d.split(".")
    s = json.load(open(f"{runs}/{d}/summary.json"))
    first, seq = None, []
    with open(f"{runs}/{d}/episodes.csv") as f:
        for row in csv.DictReader(f):
            seq.append((row["return"], row["length"]))
            if first is None and float(row["return"]) >= s["solved_threshold"]:
                first = int(row["episode"])
    res[(env, kernel)][(variant, int(seed))] = (first, s["seconds"], tuple(seq[: first or len(seq)]), len(seq))

def median(v):
    v = sorted(v); m = len(v) // 2
    return v[m] if len(v) % 2 else (v[m - 1] + v[m]) / 2

def sign_flip_p(diff):
    observed = abs(sum(diff))
    hits = total = 0
    for signs in itertools.product((1, -1), repeat=len(diff)):
        total += 1
        hits += abs(sum(s * d for s, d in zip(signs, diff))) >= observed - 1e-12
    return hits / total

rows = []
for (env, kernel), r in sorted(res.items()):
    variants = sorted({v for v, _ in r})
    base = variants[0]
    for other in variants[1:]:
        seeds = sorted(s for v, s in r if v == base and (other, s) in r)
        budget = r[(base, seeds[0])][3]
        a = [r[(base, s)][0] or budget + 1 for s in seeds]
        b = [r[(other, s)][0] or budget + 1 for s in seeds]
        diff = [y - x for x, y in zip(a, b)]
        rng = random.Random(0)
        boots = sorted(sum(rng.choice(diff) for _ in diff) / len(diff) for _ in range(4000))
        rows.append(dict(
            env=env, kernel=kernel, pair=f"{base} → {other}", n=len(seeds),
            solved=(sum(r[(base, s)][0] is not None for s in seeds), sum(r[(other, s)][0] is not None for s in seeds)),
            medians=(median(a), median(b)), mean=sum(diff) / len(diff), ci=(boots[100], boots[3899]),
            p=sign_flip_p(diff),
            distinct=(len({r[(base, s)][2] for s in seeds}), len({r[(other, s)][2] for s in seeds})),
            seconds=(sum(r[(base, s)][1] for s in seeds), sum(r[(other, s)][1] for s in seeds)),
        ))
# Holm over the rows.
order = sorted(range(len(rows)), key=lambda i: rows[i]["p"])
running = 0.0
for rank, i in enumerate(order):
    running = max(running, min(1.0, (len(rows) - rank) * rows[i]["p"]))
    rows[i]["holm"] = running
print("| domain | kernel | default → candidate | runs | solved | median episodes | mean paired difference [95 % CI] | Holm p | distinct runs | seconds (sum) |")
print("| --- | --- | --- | --: | --- | --- | --- | --: | --- | --- |")
for w in rows:
    print(f"| {w['env']} | {w['kernel']} | {w['pair']} | {w['n']} | {w['solved'][0]}, {w['solved'][1]} | "
          f"{w['medians'][0]:g} → {w['medians'][1]:g} | {w['mean']:+.1f} [{w['ci'][0]:+.1f}, {w['ci'][1]:+.1f}] | "
          f"{w['holm']:.2f} | {w['distinct'][0]}, {w['distinct'][1]} | {w['seconds'][0]:.0f} → {w['seconds'][1]:.0f} |")
