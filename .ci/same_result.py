"""Whether two simulation results are the same batch, bit for bit.

Usage: same_result.py ONE_MACHINE.json OTHER.json [--bytes]

`runs`, `summary`, `settings`, `warnings` and `theory_note` must be equal (Python reads every
number to the nearest double, so == compares bits), and so must `design` once its measured
wall-clock times (members named `*_ms`, which differ between any two runs) are removed. With
`--bytes` the two texts must also be identical byte for byte from `"runs": [` to the end.
"""
import json
import sys


def strip_times(v):
    if isinstance(v, dict):
        return {k: strip_times(x) for k, x in v.items() if not k.endswith("_ms")}
    if isinstance(v, list):
        return [strip_times(x) for x in v]
    return v


def difference(a, b):
    """The first member in which result `b` differs from the one-machine result `a` (the
    design compared without its `*_ms` timings), or None."""
    for key in ("runs", "summary", "settings", "warnings", "theory_note"):
        if a[key] != b[key]:
            return f"`{key}`"
    if strip_times(a["design"]) != strip_times(b["design"]):
        return "`design` (beyond its *_ms timings)"
    return None


if __name__ == "__main__":
    a_path, b_path = sys.argv[1:3]
    a_text, b_text = open(a_path).read(), open(b_path).read()
    a, b = json.loads(a_text), json.loads(b_text)
    diff = difference(a, b)
    if diff:
        sys.exit(f"{b_path} differs from {a_path} in {diff}")
    if "--bytes" in sys.argv[3:]:
        mark = '\n  "runs": ['
        if a_text.find(mark) < 0 or a_text[a_text.find(mark):] != b_text[b_text.find(mark):]:
            sys.exit(f"{b_path} is not {a_path} byte for byte from `runs` on")
    print(f"same batch: {len(a['runs'])} runs, summary and settings equal bit for bit ({b_path})")
