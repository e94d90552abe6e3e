"""Assemble docs/benchmarks.md from the per-stage files in docs/benchmarks/ (run after editing them)."""

from pathlib import Path

HERE = Path(__file__).resolve().parent
ORDER = ["calibration", "twin", "texture", "form", "stereo", "middlebury"]

parts = [
    "# Benchmarks\n\n"
    "Measured figures, each with the command that reproduces it. Peers run side by side with us in "
    "the same process (ratios, not absolute times, are the comparable figures: the 2-core machine was "
    "shared with other jobs during most runs, and each section states the load). Speed is never "
    "asserted in a unit test; accuracy is. Generated from `docs/benchmarks/*.md` by "
    "`python docs/make_benchmarks_md.py`.\n"
]
files = [HERE / "benchmarks" / f"{n}.md" for n in ORDER]
files += sorted(p for p in (HERE / "benchmarks").glob("*.md") if p not in files)
for p in files:
    if p.exists():
        text = p.read_text().strip()
        # demote headings one level so each stage is a section of this page
        out, fenced = [], False
        for line in text.splitlines():
            if line.startswith("```"):
                fenced = not fenced
            out.append("#" + line if line.startswith("#") and not fenced else line)
        text = "\n".join(out)
        parts.append(f"\n<!-- from docs/benchmarks/{p.name} -->\n{text}\n")
(HERE / "benchmarks.md").write_text("\n".join(parts))
print(f"wrote {HERE / 'benchmarks.md'} from {len(parts) - 1} files")
