"""The claims table of docs/reproductions.md from the reports ``blindgrasp reproduce --all``
writes.

    blindgrasp reproduce --all --out runs/reproduce
    python benchmarks/reproductions_table.py runs/reproduce > table.md

One row per claim: the study, its contact mode, the claim, the verdict in that mode (``holds``,
**fails**, or *no evidence* when a control satisfies it too), the controls' verdicts, the
verdict in the physical mode beside an ideal-contact study, and the evidence.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def rows(folder: Path) -> list[str]:
    out = ["| study | contact | claim | result | controls | physical contact | evidence |",
           "|---|---|---|---|---|---|---|"]
    for path in sorted(folder.glob("*.json")):
        rep = json.loads(path.read_text())
        if "claims" not in rep:
            continue
        phys = (rep.get("physical") or {}).get("claims")
        for i, c in enumerate(rep["claims"]):
            verdict = ("*no evidence*" if c.get("control_holds") else
                       "holds" if c["holds"] else "**fails**")
            kinds: dict[str, bool] = {}
            for k, v in c.get("controls", {}).items():
                name = k.split(" → ")[-1]
                kinds[name] = kinds.get(name, False) or v
            ctrl = ", ".join(f"{k}: {'holds' if v else 'fails'}" for k, v in kinds.items()) or "–"
            ph = "–" if phys is None else ("holds" if phys[i]["holds"] else "fails")
            ev = c["evidence"].replace("|", "/")
            out.append(f"| `{rep['study']}` | {rep.get('contact', 'physical')} | {c['claim']} "
                       f"| {verdict} | {ctrl} | {ph} | {ev} |")
    return out


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    folder = Path(argv[0] if argv else "runs/reproduce")
    print("\n".join(rows(folder)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
