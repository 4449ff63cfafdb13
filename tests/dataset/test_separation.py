"""The learner sees only the dataset on disk: nothing in popddl.learn may reach the world."""

import pkgutil
import subprocess
import sys
from pathlib import Path

import popddl

LEARN = Path(next(iter(popddl.__path__))) / "learn"


def test_importing_the_learner_does_not_import_the_world():
    code = (
        "import importlib, pkgutil, sys\n"
        "import popddl.learn as learn\n"
        "names = [m.name for m in pkgutil.walk_packages(learn.__path__, 'popddl.learn.')]\n"
        "for name in names:\n"
        "    importlib.import_module(name)\n"
        "leaked = sorted(m for m in sys.modules if m.startswith('popddl.tabletop'))\n"
        "print(len(names), leaked)\n"
        "sys.exit(1 if leaked else 0)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    count = int(done.stdout.split()[0])
    expected = len(list(pkgutil.walk_packages([str(LEARN)])))
    assert count == expected


def test_no_learn_source_mentions_the_world():
    offenders = []
    for path in LEARN.rglob("*.py"):
        text = path.read_text(encoding="utf-8")
        if "popddl.tabletop" in text or "from popddl import tabletop" in text or (
            "from .. import tabletop" in text or "from ..tabletop" in text
        ):
            offenders.append(str(path))
    assert offenders == []
