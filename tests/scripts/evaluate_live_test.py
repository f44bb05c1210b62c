#!/usr/bin/env python3
"""scripts/evaluate.py --live-only's page handling, without the daemons: the Table V section built
from a live pass's runs (per-component means, the live map's frames fused / skipped and stages, the
machine's load) replaces that section of a page in place and leaves every other section as it was.
   evaluate_live_test.py SOURCE_DIR"""
import importlib.util, os, sys, tempfile

spec = importlib.util.spec_from_file_location("evaluate", os.path.join(sys.argv[1], "scripts", "evaluate.py"))
ev = importlib.util.module_from_spec(spec)
spec.loader.exec_module(ev)
fails = 0


def check(ok, what):
    global fails
    print(("ok   " if ok else "FAIL ") + what)
    fails += 0 if ok else 1


stages = {"read": 2.0, "track": 5.0, "measure": 3.0, "index": 6.0, "associate": 7.0, "update": 4.0, "clean": 9.0, "snapshot": 1.5, "fusion": 30.0}
run = lambda fused, lm: {"fps": 29.9, "components_ms": {c: 1.0 for c in ev.COMPONENTS}, "live_map": lm}
live_map = {"frames_read": 100, "frames_fused": 96, "frames_skipped": 4, "frames_lost": 0, "surfels": 104000, "stable_surfels": 61000, "stages_ms": stages}
live = {"redkitchen": {p: run(96, live_map if p == "F2" else None) for p in ev.PROFILES},
        "LIV": {p: run(0, None) for p in ev.PROFILES}}
comp = {p: {c: 1.0 for c in ev.COMPONENTS} for p in ev.PROFILES}
lines = ev.table_v_lines(comp, live, ev.load_text(1.5, 2.5))
text = "\n".join(lines)
check(lines[0] == "## Per-component times, ms per frame (Table V)", "the section starts with its heading")
check("redkitchen (icp)" in text and "LIV (gt)" in text, "each dataset's tracking is named")
row = next((l for l in lines if l.startswith("| redkitchen |")), "")
check("| 100 / 96 / 4 / 0 | 4.0 % | 32.0 |" in row, "redkitchen row: frames, skipped share, read + fusion: " + row)
check(row.rstrip().endswith("| 104k (61k) | 29.9 |"), "redkitchen row ends with surfels and the operator's fps")
check("no live-map statistics" in next((l for l in lines if l.startswith("| LIV |")), ""), "a run without statistics says so")
check("load average 1.5 before, 2.5 after" in text, "the machine's load is stated")
check(ev.PAPER_TABLE_V in lines, "the paper's Table V figures stay in the section")

page = os.path.join(tempfile.mkdtemp(), "RESULTS.md")
open(page, "w").write("# Evaluation results\n\nintro\n\n## Per-component times, ms per frame (Table V)\n\nold table\n\n## Quality (Figure 10)\n\nquality table\n")
ev.replace_section(page, "## Per-component times, ms per frame (Table V)", lines)
out = open(page).read()
check("old table" not in out and "| redkitchen |" in out, "the old Table V section is replaced")
check(out.startswith("# Evaluation results\n\nintro\n\n## Per-component") and out.rstrip().endswith("## Quality (Figure 10)\n\nquality table"),
      "the sections before and after are kept")
print("%d failed" % fails)
sys.exit(1 if fails else 0)
