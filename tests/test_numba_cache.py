"""palpsim._numba_cache.depend_on: a cached caller recompiles when a callee module changes
(numba alone would load the old callee's code from the caller's cache)."""

import os
import subprocess
import sys
import textwrap

CALLEE = "from numba import njit\n\n@njit(cache=True)\ndef k(x):\n    return x + {add}\n"
CALLER = textwrap.dedent("""
    import os
    {hook}
    from numba import njit
    import callee

    @njit(cache=True)
    def f(x):
        return callee.k(x) * 2.0

    y = f(1.0)
    print(y, sum(f.stats.cache_hits.values()))
""")


def _run(tmp_path, add, hook):
    (tmp_path / "callee.py").write_text(CALLEE.format(add=add))
    (tmp_path / "caller.py").write_text(CALLER.format(hook=hook))
    env = dict(os.environ, PYTHONPATH=str(tmp_path) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    env.pop("NUMBA_CACHE_DIR", None)
    out = subprocess.run([sys.executable, str(tmp_path / "caller.py")], capture_output=True, text=True, env=env,
                         cwd=tmp_path, check=True).stdout.split()
    return float(out[0]), int(out[1])


def test_an_edited_callee_recompiles_the_cached_caller(tmp_path):
    hook = ("from palpsim._numba_cache import depend_on\n"
            "depend_on(__file__, os.path.join(os.path.dirname(__file__), 'callee.py'))")
    assert _run(tmp_path, 1.0, hook) == (4.0, 0)  # compiled
    assert _run(tmp_path, 1.0, hook) == (4.0, 1)  # the same sources: from the cache
    assert _run(tmp_path, 2.0, hook) == (6.0, 0)  # the callee's edit recompiles the caller


def test_without_the_hook_numba_keeps_the_old_callee(tmp_path):
    """The limitation the hook exists for (if numba fixes it, this test says so)."""
    assert _run(tmp_path, 1.0, "") == (4.0, 0)
    assert _run(tmp_path, 2.0, "") == (4.0, 1)  # stale: the caller's cache holds callee 1.0
