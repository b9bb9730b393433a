"""The CI rule of ``tests/conftest.py``: with ``CI`` set, a skipped test fails the run, and an
expected failure (``xfail``, which pytest reports as skipped) does not.

Each case runs pytest in a subprocess on a one-test file, with this project's conftest, as
``make test`` runs it.  The bug this catches: a strict ``xfail`` reproducer (tests/
test_corrected_mpc.py has one) counted as a skip, so CI went red with every test green.
"""

from __future__ import annotations

import pytest
from conftest import ROOT

pytest_plugins = ["pytester"]

CASES = {
    "passes": ("def test_ok():\n    assert True\n", 0),
    "skips": ("import pytest\n\ndef test_skip():\n    pytest.skip('missing extra')\n", 1),
    "xfails": (
        "import pytest\n\n@pytest.mark.xfail(strict=True, reason='known')\n"
        "def test_known():\n    assert False\n",
        0,
    ),
    "xpasses strictly": (
        "import pytest\n\n@pytest.mark.xfail(strict=True, reason='known')\n"
        "def test_fixed():\n    assert True\n",
        1,
    ),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_only_a_test_that_did_not_run_fails_ci(case, pytester, monkeypatch):
    source, expected_code = CASES[case]
    pytester.makeconftest((ROOT / "tests" / "conftest.py").read_text())
    pytester.makepyfile(test_case=source)
    monkeypatch.setenv("CI", "1")
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider")
    assert result.ret == expected_code, result.stdout.str()
    if case == "skips":
        result.stdout.fnmatch_lines(["*CI: 1 test(s) skipped, which CI does not allow:*"])
