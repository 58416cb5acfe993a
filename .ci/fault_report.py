"""Prints the fault suite's report and fails unless every case of every expected part held.

The fault tests (crates/bbk-cli/tests/faults.rs, crates/bbk-core/src/session/tests.rs,
crates/bbk-py/tests/test_faults.py) append one JSON line per part, {"part", "held", "cases"}, to the
file named by BBK_FAULT_REPORT. A test that fails before it reports leaves its part missing, and a
missing part fails here as surely as a case that did not hold.

    python3 .ci/fault_report.py REPORT
"""

import json
import sys

EXPECTED = [
    "kill bbk-cli experiment",
    "kill bbk-cli run --resume",
    "kill policy_search(checkpoint=)",
    "two experiments started at once on one directory",
    "a second process on a directory in use",
    "full disk (tmpfs) under bbk-cli run",
    "a file-size limit under bbk-cli run",
    "a refused --out",
    "what killed processes leave in an experiment directory",
    "a checkpoint with damaged content",
    "a checkpoint changed after bbk wrote it (edited, flipped, stripped, reformatted)",
    "a version-1 checkpoint (no checksum)",
    "a checkpoint with a field missing (the behaviour kernel's alpha)",
    "a checkpoint holding a count beyond its limit",
    "save and load of what is not a regular checkpoint file",
    "Ctrl-C during ask()",
    "Ctrl-C during BayesOpt.load()",
    "Ctrl-C during GaussianProcess.fit()",
    "Ctrl-C during policy_search()",
]

parts = {}
with open(sys.argv[1], encoding="utf-8") as f:
    for line in f:
        entry = json.loads(line)
        held, cases = parts.get(entry["part"], (0, 0))
        parts[entry["part"]] = (held + entry["held"], cases + entry["cases"])

width = max(map(len, EXPECTED + list(parts)))
failed = []
for part in EXPECTED + sorted(set(parts) - set(EXPECTED)):
    held, cases = parts.get(part, (0, 0))
    state = "missing (its test failed or did not run)" if part not in parts else f"{held} of {cases} held"
    print(f"  {part:<{width}}  {state}")
    if part not in parts or held != cases:
        failed.append(part)
held = sum(h for h, _ in parts.values())
cases = sum(c for _, c in parts.values())
print(f"fault suite: {held} of {cases} cases held in {len(parts)} of {len(EXPECTED)} parts")
if failed:
    print(f"fault suite failed: {', '.join(failed)}", file=sys.stderr)
    sys.exit(1)
