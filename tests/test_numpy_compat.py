"""The client accepts numpy >= 1.21 (Ubuntu 22.04's, under ROS Humble; replacing it breaks ROS modules
built against it). CI runs the client's tests on the newest numpy and on the oldest that has wheels
for its Python (.ci/run); nothing here can install 1.21 or 1.22 on Python 3.11, so this test reads
libiiwa/ instead: every numpy name it uses must be one checked to exist in numpy 1.21, and no call
may pass a keyword numpy added later.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

LIBIIWA = Path(__file__).resolve().parents[1] / "libiiwa"

#: numpy names libiiwa uses, each present in numpy 1.21 (and still in 2.x). Add to it only after
#: checking the numpy 1.21 reference; e.g. np.vecdot, np.concat, np.astype, np.unstack, np.trapezoid,
#: np.isdtype, np.exceptions, np.dtypes or np.acos are newer and do not belong here.
IN_NUMPY_1_21 = {
    "abs", "array", "asarray", "atleast_1d", "concatenate", "degrees", "dtype", "errstate", "flatnonzero",
    "float32", "float64", "isfinite", "isinf", "isnan", "linalg", "linalg.norm", "ndarray", "radians", "trace",
    "spacing", "where", "zeros",
}

#: Keywords numpy functions gained after 1.21 (method= 1.22, equal_nan= 1.24, copy= on asarray and
#: reshape 2.x, device= and stable= 2.0) or gained a new meaning.
NEWER_KEYWORDS = {"method", "equal_nan", "copy", "device", "stable"}


def numpy_uses(tree: ast.AST, alias: str = "np"):
    """(dotted name, keywords) of every np.<name>[.<name>] the tree reads or calls."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute):
            parts, inner = [node.attr], node.value
            while isinstance(inner, ast.Attribute):
                parts.append(inner.attr)
                inner = inner.value
            if isinstance(inner, ast.Name) and inner.id == alias:
                yield ".".join(reversed(parts)), ()
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            base = node.func
            while isinstance(base, ast.Attribute):
                base = base.value
            if isinstance(base, ast.Name) and base.id == alias:
                yield None, tuple(k.arg for k in node.keywords if k.arg)


def test_libiiwa_uses_only_numpy_names_and_keywords_that_numpy_1_21_has():
    names, keywords = set(), set()
    for path in sorted(LIBIIWA.glob("*.py")):
        source = path.read_text()
        assert not re.search(r"^\s*(from numpy|import numpy(?! as np\b))", source, re.M), \
            f"{path.name}: import numpy as np, so that this scan sees every use"
        for name, words in numpy_uses(ast.parse(source)):
            if name:
                names.add(name)
            keywords.update(words)
    assert names - IN_NUMPY_1_21 == set(), "check these exist in numpy 1.21, then list them in IN_NUMPY_1_21"
    assert keywords & NEWER_KEYWORDS == set()
    assert len(names) > 10                          # the scan found libiiwa's uses (not an empty walk)


def test_the_scan_sees_calls_attributes_and_keywords():
    tree = ast.parse("import numpy as np\nx = np.linalg.norm(np.asarray(v, copy=False))\ny: np.ndarray\n"
                     "np.quantile(a, 0.5, method='linear')")
    uses = list(numpy_uses(tree))
    assert {n for n, _ in uses if n} >= {"linalg.norm", "linalg", "asarray", "ndarray", "quantile"}
    assert {k for _, words in uses for k in words} == {"copy", "method"}


def test_the_distribution_accepts_numpy_1_21():
    pyproject = (LIBIIWA.parent / "pyproject.toml").read_text()
    assert 'dependencies = ["numpy>=1.21"]' in pyproject
