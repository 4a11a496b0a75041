"""One BLAS thread per CLI process, without importing scipy for it."""
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = """
import sys
import numpy
from threadpoolctl import threadpool_info
from dbbkit._blas import single_threaded_blas_for_process
with single_threaded_blas_for_process():
    loaded = any(m.startswith("scipy") for m in sys.modules)
    import scipy.linalg  # its own BLAS, loaded after the limit was set
    threads = sorted({i["num_threads"] for i in threadpool_info()})
    apis = len(threadpool_info())
print(loaded, threads, apis)
"""


def _child_env() -> dict[str, str]:
    """This process' environment without the BLAS thread variables, dbbkit importable."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in [env.get("PYTHONPATH")] if p])
    return env


def test_numpy_loaded_first_one_thread_everywhere_and_no_scipy_import():
    env = _child_env()
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True,
                         text=True, check=True).stdout.split(maxsplit=1)
    assert out[0] == "False"  # the limit itself imported no scipy
    threads, apis = out[1].rsplit(maxsplit=1)
    assert threads == "[1]" and int(apis) >= 2  # numpy's BLAS and scipy's: one thread each


SECOND_CALL = """
import sys
import numpy
from dbbkit._blas import single_threaded_blas_for_process
with single_threaded_blas_for_process():
    pass
with single_threaded_blas_for_process():  # the variables are its own: still no scipy
    pass
print(any(m.startswith("scipy") for m in sys.modules))
"""


def test_a_second_call_in_the_same_process_imports_no_scipy_either():
    env = _child_env()
    out = subprocess.run([sys.executable, "-c", SECOND_CALL], env=env, capture_output=True,
                         text=True, check=True).stdout.split()
    assert out == ["False"]


def test_a_thread_count_the_user_set_is_kept():
    env = _child_env()
    env["OMP_NUM_THREADS"] = "2"
    script = ("import os\nfrom dbbkit._blas import single_threaded_blas_for_process\n"
              "with single_threaded_blas_for_process():\n    pass\n"
              "print(os.environ['OMP_NUM_THREADS'], os.environ['OPENBLAS_NUM_THREADS'])")
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                         text=True, check=True).stdout.split()
    assert out == ["2", "1"]


def test_one_blas_thread_is_known_inside_the_contexts_only():
    from dbbkit import _blas
    assert not _blas.one_blas_thread()
    with _blas.single_threaded_blas():
        assert _blas.one_blas_thread()
        with _blas.single_threaded_blas():
            assert _blas.one_blas_thread()
        assert _blas.one_blas_thread()
    assert not _blas.one_blas_thread()


CLI_SCRIPT = """
import sys
import argparse
from dbbkit import cli
assert "numpy" not in sys.modules
seen = []
def command(args):
    seen.append("threadpoolctl" in sys.modules)  # before the check below imports it
    from threadpoolctl import threadpool_info
    seen.append(sorted({i["num_threads"] for i in threadpool_info()}))
    return 0
build = cli.build_parser
class Parser:
    def parse_args(self, argv):
        build()  # the real parser loads numpy (and its BLAS)
        assert "numpy" in sys.modules
        return argparse.Namespace(func=command, debug=False)
cli.build_parser = Parser
assert cli.main(["anything"]) == 0
print(seen)
"""


def test_the_command_line_limits_blas_before_numpy_loads_without_threadpoolctl():
    env = _child_env()
    out = subprocess.run([sys.executable, "-c", CLI_SCRIPT], env=env, capture_output=True,
                         text=True, check=True).stdout.strip()
    assert out == "[False, [1]]"
