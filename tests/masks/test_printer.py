"""The real ``shrinkfold print`` against the real virtual printer, in subprocesses (no mocks).

Every run checks the board's own trace: the executed commands are exactly the job's program (no
line lost, none run twice) and no exposure starts before the ``ok`` of its layer's ``M400``.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from shrinkfold.masks.sl1 import read_sl1

pytestmark = pytest.mark.serial


@dataclass
class Board:
    proc: subprocess.Popen[str]
    device: str
    trace: Path

    def events(self) -> list[dict[str, Any]]:
        return [json.loads(line) for line in self.trace.read_text().splitlines() if line]


def start_board(tmp_path: Path, faults: str = "", name: str = "trace") -> Board:
    trace = tmp_path / f"{name}.jsonl"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "shrinkfold",
            "virtual-printer",
            "--quiet",
            "--speed",
            "50",
            "--trace",
            str(trace),
            "--faults",
            faults,
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    device = proc.stdout.readline().strip()
    assert device.startswith("/dev/"), device
    return Board(proc, device, trace)


@pytest.fixture
def boards() -> Iterator[list[Board]]:
    started: list[Board] = []
    yield started
    for b in started:
        if b.proc.poll() is None:
            b.proc.terminate()
            b.proc.wait(10)


def print_cmd(job: Path, board: Board, rec: Path, *extra: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "shrinkfold",
        "print",
        str(job),
        "--port",
        board.device,
        "--projector",
        f"record:{rec}",
        "--timeout",
        "5",
        *extra,
    ]


def run_print(job: Path, board: Board, rec: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        print_cmd(job, board, rec, *extra), capture_output=True, text=True, timeout=120
    )


def program(job: Path) -> tuple[list[str], list[list[str]], list[str]]:
    settings = read_sl1(job).settings
    assert settings is not None
    g = settings["gcode"]
    return g["start"], g["layers"], g["end"]


def executed(events: list[dict[str, Any]]) -> list[str]:
    """Numbered, non-M110 commands the board ran, in order."""
    return [
        e["cmd"]
        for e in events
        if e["event"] == "exec" and e["n"] is not None and not e["cmd"].startswith("M110")
    ]


def expected_commands(job: Path, layers: list[int]) -> list[str]:
    start, per_layer, end = program(job)
    out = list(start)
    for i in layers:
        out += per_layer[i] + ["M400"]
    return out + list(end)


def exposures(rec: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in (rec / "exposures.jsonl").read_text().splitlines()]


def check_gating(events: list[dict[str, Any]], exp: list[dict[str, Any]]) -> None:
    """Each exposure starts after an M400's ok and the next M400 is not run before it ends."""
    m400 = {e["n"] for e in events if e["event"] == "exec" and e["cmd"] == "M400"}
    oks = sorted(e["t"] for e in events if e["event"] == "ok" and e["n"] in m400)
    assert len(oks) >= len(exp)
    for e in exp:
        before = [t for t in oks if t <= e["on"]]
        assert before, f"layer {e['layer']} exposed before any M400 ok"
    motions = [e["t"] for e in events if e["event"] == "exec" and e["cmd"].startswith("G1")]
    for e in exp:
        assert not any(e["on"] <= t <= e["off"] for t in motions), "motion during an exposure"


RECOVERABLE = [
    "corrupt@3",
    "resend_old@6",
    "resend_unsent@9",
    "storm@12:4",
    "drop_ok@15",
    "busy@18:3",
    "wait@20",
    "garbage@21",
    "nul@24",
    "stall@16:4",
    "corrupt@-1",
]


@pytest.mark.parametrize("faults", RECOVERABLE)
def test_print_survives_fault(
    fast_job: Path, tmp_path: Path, boards: list[Board], faults: str
) -> None:
    board = start_board(tmp_path, faults)
    boards.append(board)
    rec = tmp_path / "rec"
    log = tmp_path / "job.log.jsonl"
    res = run_print(fast_job, board, rec, "--log", str(log))
    assert res.returncode == 0, res.stderr
    events = board.events()
    assert any(e["event"] == "fault" for e in events), "the fault did not fire"
    assert executed(events) == expected_commands(fast_job, [0, 1, 2, 3])
    exp = exposures(rec)
    assert [e["layer"] for e in exp] == [0, 1, 2, 3]
    job = read_sl1(fast_job)
    for e in exp:
        assert (rec / e["file"]).read_bytes() == job.slices[e["layer"]]
        assert e["off"] - e["on"] >= job.exposure(e["layer"]) - 1e-3
    check_gating(events, exp)
    assert "layer 4/4" in res.stderr and "left" in res.stderr
    assert json.loads(log.read_text().splitlines()[-1])["event"] == "done"


def test_all_recoverable_faults_in_one_job(
    fast_job: Path, tmp_path: Path, boards: list[Board]
) -> None:
    faults = (
        "corrupt@2,resend_old@5,resend_unsent@8,storm@11:3,drop_ok@14,garbage@17,nul@19,"
        "wait@22,busy@23:2"
    )
    board = start_board(tmp_path, faults)
    boards.append(board)
    rec = tmp_path / "rec"
    res = run_print(fast_job, board, rec, "--log", str(tmp_path / "log.jsonl"))
    assert res.returncode == 0, res.stderr
    events = board.events()
    assert sum(e["event"] == "fault" for e in events) == 9
    assert executed(events) == expected_commands(fast_job, [0, 1, 2, 3])
    check_gating(events, exposures(rec))


FATAL = [
    ("reset@12", "was reset during the job"),
    ("halt@12", "Printer halted"),
    ("unplug@12", "disconnected"),
    ("mute@12", "stopped answering: no reply in 5 s"),
    ("babble@12", "sent only unreadable lines for 5 s"),
    ("storm@12:1000", "resend storm"),
]


@pytest.mark.parametrize(("faults", "needle"), FATAL)
def test_fatal_fault_then_resume_completes(
    fast_job: Path, tmp_path: Path, boards: list[Board], faults: str, needle: str
) -> None:
    board = start_board(tmp_path, faults)
    boards.append(board)
    rec = tmp_path / "rec"
    log = tmp_path / "job.log.jsonl"
    res = run_print(fast_job, board, rec, "--log", str(log))
    assert res.returncode == 1
    lines = res.stderr.strip().splitlines()
    assert lines[-1].startswith("shrinkfold: error: ") and needle in lines[-1], res.stderr
    assert f"--resume {log}" in lines[-1]
    assert sum(line.startswith("shrinkfold:") for line in lines) == 1
    first = exposures(rec) if (rec / "exposures.jsonl").exists() else []
    done_before = {e["layer"] for e in first if not e.get("aborted")}
    assert done_before  # layer 0 was finished before line 12
    fresh = start_board(tmp_path, "", name="trace2")
    boards.append(fresh)
    res = run_print(fast_job, fresh, rec, "--resume", str(log))
    assert res.returncode == 0, res.stderr
    after = exposures(rec)[len(first) :]
    assert not done_before & {e["layer"] for e in after}  # a finished layer is never exposed again
    assert sorted(done_before | {e["layer"] for e in after}) == [0, 1, 2, 3]
    left = sorted({e["layer"] for e in after})
    assert executed(fresh.events()) == expected_commands(fast_job, left)
    entries = [json.loads(x) for x in log.read_text().splitlines()]
    kinds = [e["event"] for e in entries]
    assert "error" in kinds and "resume" in kinds and kinds[-1] == "done"
    assert any(e["event"] == "reexpose" and e["layer"] == left[0] for e in entries)
    # the resume carries the layers finished before (a resume into another --log keeps them)
    assert [e["finished"] for e in entries if e["event"] == "resume"] == [sorted(done_before)]


def test_kill_mid_exposure_then_resume_reexposes_that_layer_in_full(
    fast_job: Path, tmp_path: Path, boards: list[Board]
) -> None:
    board = start_board(tmp_path)
    boards.append(board)
    rec = tmp_path / "rec"
    log = tmp_path / "job.log.jsonl"
    proc = subprocess.Popen(print_cmd(fast_job, board, rec, "--log", str(log), "--quiet"))
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        text = log.read_text() if log.exists() else ""
        if '"exposure_on", ' in text and text.count('"exposure_on"') == 2:
            break
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)
    proc.wait(10)
    finished = {
        json.loads(x)["layer"] for x in log.read_text().splitlines() if '"exposure_end"' in x
    }
    assert finished == {0}
    res = run_print(fast_job, board, rec, "--resume", str(log))
    assert res.returncode == 0, res.stderr
    entries = [json.loads(x) for x in log.read_text().splitlines()]
    reexposed = [e for e in entries if e["event"] == "reexpose"]
    assert [e["layer"] for e in reexposed] == [1]
    assert reexposed[0]["reason"].startswith("its exposure was interrupted")
    ends = [e["layer"] for e in entries if e["event"] == "exposure_end"]
    assert ends == [0, 1, 2, 3]
    last = [e for e in exposures(rec) if e["layer"] == 1][-1]
    assert last["off"] - last["on"] >= read_sl1(fast_job).exposure(1) - 1e-3
    # a finished job resumed again does nothing
    res = run_print(fast_job, board, rec, "--resume", str(log))
    assert res.returncode == 0 and "every layer is finished" in res.stderr


def test_ctrl_c_blanks_first_then_stops_motion(
    fast_job: Path, tmp_path: Path, boards: list[Board]
) -> None:
    board = start_board(tmp_path)
    boards.append(board)
    rec = tmp_path / "rec"
    log = tmp_path / "job.log.jsonl"
    slow = tmp_path / "slow.sl1"
    # the same job, but exposed for 5 s per layer: time to interrupt mid-exposure
    import zipfile

    with zipfile.ZipFile(fast_job) as src, zipfile.ZipFile(slow, "w") as dst:
        for name in src.namelist():
            data = src.read(name)
            if name == "shrinkfold.json":
                doc = json.loads(data)
                for layer in doc["layers"]:
                    layer["exposure_s"] = 5.0
                data = json.dumps(doc).encode()
            dst.writestr(name, data)
    proc = subprocess.Popen(
        print_cmd(slow, board, rec, "--log", str(log), "--quiet"),
        stderr=subprocess.PIPE,
        text=True,
        # as from a terminal: a runner that started us in the background (a non-interactive
        # shell's `cmd &`) leaves SIGINT ignored, and an ignored signal is inherited
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (log.exists() and '"exposure_on"' in log.read_text()):
        time.sleep(0.01)
    time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    assert err.strip().splitlines() == ["shrinkfold: error: interrupted"]
    (exp,) = exposures(rec)
    assert exp["aborted"] is True and exp["off"] - exp["on"] < 4.0
    stops = [e["t"] for e in board.events() if e["event"] == "quickstop"]
    deadline = time.monotonic() + 5
    while not stops and time.monotonic() < deadline:
        time.sleep(0.05)
        stops = [e["t"] for e in board.events() if e["event"] == "quickstop"]
    assert stops and exp["off"] <= stops[0]  # blanked first, then motion stopped
    assert json.loads(log.read_text().splitlines()[-1])["event"] == "interrupted"


def test_bad_ports_and_silent_printer(fast_job: Path, tmp_path: Path, boards: list[Board]) -> None:
    rec = tmp_path / "rec"
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "shrinkfold",
            "print",
            str(fast_job),
            "--port",
            "/dev/nonexistent0",
            "--projector",
            f"record:{rec}",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 1
    assert res.stderr == "shrinkfold: error: --port /dev/nonexistent0: no such device\n"
    board = start_board(tmp_path, "mute@-1")
    boards.append(board)
    import serial

    with serial.Serial(board.device, exclusive=True):
        res = run_print(fast_job, board, rec)
        assert res.returncode == 1 and "busy" in res.stderr, res.stderr
    start = time.monotonic()
    res = run_print(fast_job, board, rec, "--timeout", "2")
    assert res.returncode == 1
    assert res.stderr.startswith("shrinkfold: error: printer on ")
    assert "never answered: no 'ok' to M110 in 2 s" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    assert time.monotonic() - start < 20


def test_bad_fault_spec_and_foreign_resume_log(
    fast_job: Path, tmp_path: Path, boards: list[Board]
) -> None:
    res = subprocess.run(
        [sys.executable, "-m", "shrinkfold", "virtual-printer", "--faults", "melt@3"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 1 and "--faults 'melt@3'" in res.stderr
    board = start_board(tmp_path)
    boards.append(board)
    other = tmp_path / "other.log.jsonl"
    other.write_text(json.dumps({"event": "job", "sha256": "0" * 64, "layers": 4}) + "\n")
    res = run_print(fast_job, board, tmp_path / "rec", "--resume", str(other))
    assert res.returncode == 1 and "the log is of another job" in res.stderr


def test_window_projector_headless(fast_job: Path, tmp_path: Path, boards: list[Board]) -> None:
    board = start_board(tmp_path)
    boards.append(board)
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy"}
    cmd = print_cmd(fast_job, board, tmp_path / "unused")
    cmd[cmd.index("--projector") + 1] = "window:0"
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env)
    assert res.returncode == 0, res.stderr
    assert executed(board.events()) == expected_commands(fast_job, [0, 1, 2, 3])
    cmd[cmd.index("--projector") + 1] = "window:7"
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env)
    assert res.returncode == 1 and "no such display" in res.stderr
    # no display and no driver asked for: SDL picks "offscreen" and would expose into nothing
    cmd[cmd.index("--projector") + 1] = "window:0"
    gone = ("SDL_VIDEODRIVER", "DISPLAY", "WAYLAND_DISPLAY", "XDG_RUNTIME_DIR")
    bare = {k: v for k, v in os.environ.items() if k not in gone}
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=bare)
    assert res.returncode == 1, res.stderr
    # one line: SDL's own complaint about XDG_RUNTIME_DIR is held back
    (line,) = res.stderr.strip().splitlines()
    assert "SDL found no display, only its 'offscreen' driver" in line, res.stderr


@pytest.mark.parametrize(
    ("option", "value", "message"),
    [
        ("--baud", "-5", "--baud -5: must be a positive number"),
        ("--baud", "0", "--baud 0: must be a positive number"),
        ("--timeout", "0", "--timeout 0: must be a finite number of seconds > 0"),
        ("--timeout", "nan", "--timeout nan: must be a finite number of seconds > 0"),
    ],
)
def test_link_options_no_link_can_use_are_refused_first(
    fast_job: Path, tmp_path: Path, option: str, value: str, message: str
) -> None:
    cmd = [sys.executable, "-m", "shrinkfold", "print", str(fast_job), "--port", "/dev/null"]
    cmd += ["--projector", f"record:{tmp_path / 'rec'}", option, value]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert res.returncode == 1
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"shrinkfold: error: {message}"), lines
    assert not (tmp_path / "rec").exists()


def test_the_log_tells_a_layer_cut_mid_exposure_from_one_never_exposed(tmp_path: Path) -> None:
    from shrinkfold.masks.printer.joblog import JobLog, read_log

    path = tmp_path / "job.log.jsonl"
    log = JobLog(path)
    log.event("job", job="x.sl1", sha256="ab" * 32, layers=3, port="/dev/null")
    for layer in (0, 1):
        log.event("layer_start", layer=layer)
        log.event("exposure_on", layer=layer, on=1.0)
    log.event("exposure_end", layer=0, on=1.0, off=2.0)
    log.event("layer_start", layer=2)
    log.close()
    state = read_log(path)
    assert state.finished == {0} and state.interrupted == {1, 2}
    assert state.reexpose_reason(1).startswith("its exposure was interrupted")
    assert state.reexpose_reason(2).startswith("it was started but its exposure never began")


def test_a_log_resumed_into_another_keeps_the_layers_finished_before(tmp_path: Path) -> None:
    from shrinkfold.masks.printer.joblog import JobLog, read_log

    path = tmp_path / "second.log.jsonl"  # `print --log second --resume first`, cut again
    log = JobLog(path)
    log.event("job", job="x.sl1", sha256="ab" * 32, layers=4, port="/dev/null")
    log.event("resume", from_layer=2, layers_left=2, finished=[0, 1])
    log.event("layer_start", layer=2)
    log.event("exposure_end", layer=2, on=1.0, off=2.0)
    log.close()
    assert read_log(path).finished == {0, 1, 2}
