"""Output that is complete or absent: real SIGINT / SIGTERM sent to ``octoskill`` mid-run.

The command runs in a subprocess of its own session. The test watches the
temporary directories beside ``--out``, freezes the process (SIGSTOP) at the
moment it wants (refining, before the output exists; with some figures
drawn, which starts during the pipeline; with the model saved; with every
figure moved in and the page not yet written), sends the signal and lets it
go on (SIGCONT). Then: exit code 130 / 143, one line on
stderr, ``--out`` absent (or exactly as it was, with ``--force``), nothing
temporary left beside it, and no process of the run (figure workers) alive.
SIGINT goes to the whole process group, as a Ctrl-C in a terminal sends it;
SIGTERM to the process alone, as ``kill PID`` does.
"""

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")

MESSAGES = {signal.SIGINT: ("octoskill: interrupted", 130), signal.SIGTERM: ("octoskill: terminated", 143)}
FIGURE_SUFFIXES = (".png", ".gif")


def _finished(directory: Path) -> list:
    """Figures finished in ``directory`` (temporary files start with a dot)."""
    try:
        return [p for p in directory.iterdir() if p.suffix in FIGURE_SUFFIXES and not p.name.startswith(".")]
    except OSError:
        return []


def _temporaries(parent: Path, out: Path) -> list:
    return sorted(p for p in parent.iterdir() if p.name.startswith(f".{out.name}."))


def _moments(parent: Path, out: Path, stderr: Path) -> set:
    """Where the run is: the moments tested that hold now.

    Beside ``out`` are the output's temporary directory (``.out.*.tmp``,
    renamed to ``out`` at the end) and the figures drawn while the pipeline
    still computes (``.out.figures.*.tmp``).
    """
    dirs = [p for p in _temporaries(parent, out) if p.is_dir()]
    figures = [p for p in dirs if p.name.startswith(f".{out.name}.figures.")]
    output = [p for p in dirs if p not in figures]
    now = set()
    if not output and "refinement" in stderr.read_text(errors="replace"):
        now.add("pipeline")
    if figures and _finished(figures[0]):
        now.add("figures")
    if output:
        tmp = output[0]
        moved = (tmp / "animation.gif").exists()
        if (tmp / "policy.npz").exists() and not moved:
            now.add("saved")
        if moved and not (tmp / "report.html").exists():
            now.add("report")
    return now


def _snapshot(directory: Path) -> dict:
    if not directory.exists():
        return {}
    return {str(p.relative_to(directory)): (p.read_bytes() if p.is_file() else None)
            for p in sorted(directory.rglob("*"))}


def _alive_in_group(pgid: int) -> list:
    """Processes (pid, command) whose process group is ``pgid``."""
    alive = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            if int(fields[2]) == pgid and fields[0] != "Z":
                alive.append((int(entry.name), (entry / "cmdline").read_bytes()[:120]))
        except (OSError, IndexError, ValueError):
            continue
    return alive


def _left_alive(pgid: int) -> list:
    """The processes of group ``pgid`` still alive once its leader has exited and 30 s have passed.

    The run's other processes (figure workers, loky's helper) go with it, not always at once.
    """
    deadline = time.monotonic() + 30
    while _alive_in_group(pgid) and time.monotonic() < deadline:
        time.sleep(0.1)
    return _alive_in_group(pgid)


def interrupt(tmp_path: Path, moment: str, signum: int, *, force: bool = False, command=("demo",)) -> dict:
    """Run ``octoskill COMMAND --out OUT``, signal it at ``moment``; what is left (a dict)."""
    parent = tmp_path / "runs"
    parent.mkdir(exist_ok=True)
    out = parent / "out"
    if force:
        out.mkdir()
        (out / "notes.txt").write_text("a user's own file\n")
        (out / "report.html").write_text("<p>an earlier report</p>\n")
        (out / "mine").mkdir()
        (out / "mine" / "data.csv").write_text("t,x\n0,1\n")
    before = _snapshot(out)
    stderr_path = tmp_path / "stderr.txt"
    args = [sys.executable, "-m", "octoskill", *command, "--runs", "3", "--iterations", "4", "--out", str(out)]
    if moment != "pipeline":
        args.append("--quiet")  # the pipeline moment is seen on the progress bar
    if force:
        args.append("--force")
    with open(stderr_path, "wb") as err:
        # The child gets Ctrl-C's default disposition, as in a terminal: a test
        # run in the background of a shell starts with SIGINT ignored, and
        # the child would inherit that.
        proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err,
                                start_new_session=True,
                                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        seen = set()
        try:
            deadline = time.monotonic() + 300
            while proc.poll() is None and time.monotonic() < deadline:
                if moment in _moments(parent, out, stderr_path):
                    os.kill(proc.pid, signal.SIGSTOP)
                    seen = _moments(parent, out, stderr_path)  # where it stopped, exactly
                    if signum == signal.SIGINT:
                        os.killpg(proc.pid, signum)  # a Ctrl-C reaches every process of the group
                    else:
                        os.kill(proc.pid, signum)
                    os.kill(proc.pid, signal.SIGCONT)
                    break
                time.sleep(0.002)
            code = proc.wait(timeout=300)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
    return {"moment": seen, "code": code, "stderr": stderr_path.read_text(errors="replace"),
            "out": out, "before": before, "after": _snapshot(out),
            "temporaries": [p.name for p in _temporaries(parent, out)],
            "alive": _left_alive(proc.pid)}


def _check(result, signum, moment):
    message, code = MESSAGES[signum]
    assert moment in result["moment"], (result["moment"], result["stderr"][-500:])
    assert result["code"] == code, result["stderr"][-2000:]
    text = re.sub(r"\x1b\[[0-9;]*[A-Za-z]", "", result["stderr"])  # the bars' cursor moves
    lines = [line.strip() for line in text.replace("\r", "\n").splitlines() if line.strip()]
    if moment == "pipeline":  # progress bars before it
        assert lines[-1] == message and sum(line.startswith("octoskill:") for line in lines) == 1, lines
    else:
        assert lines == [message]
    assert result["temporaries"] == []
    assert result["alive"] == []


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("moment", ["pipeline", "saved", "figures", "report"])
def test_demo_interrupted_leaves_nothing(tmp_path, moment, signum):
    result = interrupt(tmp_path, moment, signum)
    _check(result, signum, moment)
    assert not result["out"].exists()


@pytest.mark.parametrize(("moment", "signum"), [("saved", signal.SIGTERM), ("figures", signal.SIGINT),
                                                ("report", signal.SIGTERM)],
                         ids=["saved-SIGTERM", "figures-SIGINT", "report-SIGTERM"])
def test_demo_force_interrupted_keeps_old_output(tmp_path, moment, signum):
    result = interrupt(tmp_path, moment, signum, force=True)
    _check(result, signum, moment)
    assert result["after"] == result["before"]  # not one byte changed, a user's files with it


def test_demo_force_replaces_only_its_own_files(tmp_path):
    """Not interrupted: the new run's files replace the old of the same names; the user's stay."""
    result = interrupt(tmp_path, "never", signal.SIGTERM, force=True)
    assert result["code"] == 0
    after, before = result["after"], result["before"]
    assert after["notes.txt"] == before["notes.txt"] and after["mine/data.csv"] == before["mine/data.csv"]
    assert after["report.html"] != before["report.html"] and after["report.html"].startswith(b"<!DOCTYPE")
    assert {"metrics.json", "model.npz", "policy.npz", "tips.png", "animation.gif"} <= set(after)
    assert result["temporaries"] == [] and result["alive"] == []


@pytest.mark.parametrize(("interrupt_exc", "code", "message"),
                         [(KeyboardInterrupt(), 130, "octoskill: interrupted"),
                          ("terminated", 143, "octoskill: terminated")], ids=["SIGINT", "SIGTERM"])
def test_interrupt_wrapped_by_an_import_is_still_an_interrupt(tmp_path, monkeypatch, capsys,
                                                              interrupt_exc, code, message):
    """A signal during an extension module's initialisation (seen in CI: SIGTERM while
    matplotlib's Agg backend loaded) arrives as ``ImportError("initialization failed")``
    caused by the interrupt; the command still exits as interrupted, with one line."""
    import octoskill.pipeline
    from octoskill import cli
    from octoskill._files import Terminated

    cause = Terminated(signal.SIGTERM) if interrupt_exc == "terminated" else interrupt_exc

    def run_demo(*args, **kwargs):
        try:
            raise cause
        except BaseException as exc:
            raise ImportError("initialization failed") from exc

    monkeypatch.setattr(octoskill.pipeline, "run_demo", run_demo)
    assert cli.main(["demo", "--out", str(tmp_path / "out"), "--quiet"]) == code
    assert capsys.readouterr().err.splitlines() == [message]


HANDOVER_INTERRUPTED = """
import signal, sys, threading
import octoskill as o
from octoskill.report import FigureWork

chain = o.decompose(o.smooth(o.synthetic_reach(seed=0)))
work = FigureWork(n_jobs=2)
for warm in work._warm:  # the worker started, so that the figure is handed over at once, as in a demo
    warm.result()
ids = work._executor._work_ids   # where loky's submit queues a job it has registered
put = ids.put

def ctrl_c_elsewhere():
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    signal.raise_signal(signal.SIGINT)

def a_call():  # Python runs a pending signal's handler at a call
    pass

def interrupted_put(*args, **kwargs):
    ids.put = put
    thread = threading.Thread(target=ctrl_c_elsewhere)
    thread.start()
    thread.join()
    a_call()
    return put(*args, **kwargs)

ids.put = interrupted_put
try:
    work.submit_ready(chain=chain)
except KeyboardInterrupt:
    print("interrupted")
    sys.exit(130)
print("not interrupted")
"""


def test_ctrl_c_while_a_figure_is_handed_over_lets_python_exit():
    """A Ctrl-C that the system delivers to another thread while a figure is handed to a worker
    (inside loky's ``submit``; seen in CI) is raised after the hand-over: the job is queued, and
    Python, left to clean up at exit, exits. Raised mid-``submit``, it left the job registered but
    never queued, and the exit waited for it for ever."""
    proc = subprocess.Popen([sys.executable, "-c", HANDOVER_INTERRUPTED], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        out, err = proc.communicate(timeout=300)  # a hang, not a time: it exits in seconds
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)  # its workers with it, which hold its pipes
            proc.communicate()
    assert (proc.returncode, out) == (130, "interrupted\n"), err[-2000:]
    assert _left_alive(proc.pid) == []
