#!/usr/bin/env python3
"""Copy the front-end files listed under "vendor" in package.json from node_modules (installed
by `npm ci`) to static/vendor/, where the dashboard serves them. static/vendor is not committed."""

import json
import shutil
import sys
from pathlib import Path

root = Path(__file__).resolve().parent.parent
spec = json.loads((root / "package.json").read_text())["vendor"]
target = root / "static" / "vendor"
target.mkdir(parents=True, exist_ok=True)
missing = []
for name, source in spec.items():
    src = root / "node_modules" / source
    if not src.exists():
        missing.append(source)
        continue
    dst = target / name
    if src.is_dir():
        shutil.rmtree(dst, ignore_errors=True)
        shutil.copytree(src, dst)
    else:
        shutil.copy2(src, dst)
if missing:
    sys.exit("missing in node_modules (run npm ci): " + ", ".join(missing))
print(f"vendored {len(spec)} front-end files into {target.relative_to(root)}")
