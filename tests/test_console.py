"""The `rig` console script's entry (rig/console.py): Ctrl-C while the CLI's libraries
load ends the script with 130 and no traceback."""

from __future__ import annotations

import signal
import subprocess
import sys

# A CLI that takes long to load, so the test can interrupt it there: the entry's
# handler must already be in place when the import starts.
SLOW_CLI = """
import sys, time
class SlowCli:
    def find_spec(self, name, path=None, target=None):
        if name == "rig.cli":
            print("loading", flush=True)
            time.sleep(30)
        return None
sys.meta_path.insert(0, SlowCli())
from rig.console import main
sys.exit(main())
"""


def test_ctrl_c_while_the_cli_loads_exits_130_without_a_traceback():
    p = subprocess.Popen([sys.executable, "-c", SLOW_CLI], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "loading"
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(5)
    assert p.returncode == 130 and err == ""


def test_after_loading_ctrl_c_is_the_clis_own_again():
    """The entry hands Ctrl-C back (KeyboardInterrupt) before the CLI runs."""
    code = ("import signal, rig.cli\n"
            "rig.cli.main = lambda: print(signal.getsignal(signal.SIGINT) is "
            "signal.default_int_handler) or 0\n"
            "from rig.console import main\nmain()\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == "True", r.stderr
