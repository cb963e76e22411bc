"""backends.run_jobs: the process pool and Ray give the same results, files and failure reports.

Ray runs against a private head on 127.0.0.1 started here (``ray start --head``, its own
session and temp dir) and stopped at the end by killing exactly its processes (``ray stop``
would stop every Ray on the machine).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

from scanbot_common.backends import run_jobs


def draw(job: dict) -> dict:
    """A cheap deterministic job: random numbers from the job's seed, returned as files."""
    if job.get("fail"):
        raise ValueError(f"job {job['id']} fails on purpose")
    x = np.random.default_rng(job["seed"]).standard_normal(2000)
    return {
        "id": job["id"],
        "sum": float(x.sum()),
        "threads": (os.environ.get("OMP_NUM_THREADS"), os.environ.get("NUMBA_NUM_THREADS")),
        "files": {
            f"draws/{job['id']}.bin": x.tobytes(),
            f"draws/{job['id']}.json": json.dumps({"seed": job["seed"], "sum": float(x.sum())}),
        },
    }


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _kill_tree(pgid: int) -> list[int]:
    """Kill every process of the head's process group and their descendants (the workers,
    which have process groups of their own); returns the pids still alive."""
    procs = {}
    for p in psutil.process_iter():
        try:
            if os.getpgid(p.pid) == pgid:
                procs[p.pid] = p
                for c in p.children(recursive=True):
                    procs[c.pid] = c
        except (psutil.Error, ProcessLookupError):
            pass
    for p in procs.values():
        with contextlib.suppress(psutil.Error):
            p.send_signal(signal.SIGKILL)
    _, alive = psutil.wait_procs(list(procs.values()), timeout=10)
    return [p.pid for p in alive]


@pytest.fixture(scope="module")
def ray_head():
    """The address of a private Ray head (2 CPUs) on 127.0.0.1; no processes left afterwards.

    Its own ports throughout (the Ray Client server would take 10001), so that concurrent runs
    on one machine do not collide."""
    import ray

    # the test module's functions are not importable on the workers: ship them by value
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    temp = tempfile.mkdtemp(prefix="rt", dir="/tmp")  # short: Ray's socket paths
    port, client_port = _free_port(), _free_port()
    env = dict(os.environ, RAY_AUTH_MODE="disabled")  # no token files in ~/.ray
    ray_cli = shutil.which("ray", path=str(Path(sys.executable).parent)) or "ray"
    saved = os.environ.get("RAY_AUTH_MODE")
    os.environ["RAY_AUTH_MODE"] = "disabled"  # the driver must match the head
    head = subprocess.Popen(
        [ray_cli, "start", "--head", "--node-ip-address=127.0.0.1", f"--port={port}",
         "--num-cpus=2", "--include-dashboard=false", "--disable-usage-stats",
         f"--temp-dir={temp}", f"--ray-client-server-port={client_port}",
         f"--dashboard-agent-listen-port={_free_port()}"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        start_new_session=True,
    )  # fmt: skip
    try:
        out, _ = head.communicate(timeout=60)
        assert head.returncode == 0, out
        yield f"127.0.0.1:{port}"
    finally:
        if head.poll() is None:
            head.kill()
            head.wait()
        left = _kill_tree(head.pid)
        if saved is None:
            os.environ.pop("RAY_AUTH_MODE", None)
        else:
            os.environ["RAY_AUTH_MODE"] = saved
        ray.cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
        for p in psutil.process_iter(["cmdline"]):
            try:
                if any(temp in a for a in p.info["cmdline"] or ()):
                    left.append(p.pid)
            except psutil.Error:
                pass
        shutil.rmtree(temp, ignore_errors=True)
        assert not left, f"Ray processes left behind: {left}"


def _files(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


def test_cheap_jobs_process_and_ray_agree(ray_head, tmp_path):
    def jobs(name):
        return [{"id": f"j{k}", "seed": 1000 + k, "out": str(tmp_path / name)} for k in range(6)]

    serial = run_jobs(jobs("serial"), draw, workers=1, progress=False)
    pool = run_jobs(jobs("pool"), draw, workers=2, progress=False)
    t0 = time.perf_counter()
    on_ray = run_jobs(jobs("ray"), draw, workers=2, backend="ray", ray_address=ray_head)
    t_ray = time.perf_counter() - t0
    assert [r["id"] for r in pool] == [f"j{k}" for k in range(6)]  # job order, "files" removed
    assert all("files" not in r for r in serial + pool + on_ray)
    one = ("1", "1")  # the one-thread environment in every worker
    assert all(r["threads"] == one for r in pool + on_ray)

    def strip(rs):
        return [{k: v for k, v in r.items() if k != "threads"} for r in rs]

    assert strip(serial) == strip(pool) == strip(on_ray)
    files = _files(tmp_path / "serial")
    assert len(files) == 12 and not any(n.endswith(".tmp") for n in files)
    assert files == _files(tmp_path / "pool") == _files(tmp_path / "ray")
    print(f"6 cheap jobs on Ray (connect, run, disconnect): {t_ray:.1f} s", file=sys.stderr)


# ------------------------------------------------------------------ a real episode

_TIMING = ("wall_s",)


def _no_timing(x):
    """Drop wall-clock fields (wall_s, *_ms, wall_*) at any depth."""
    if isinstance(x, dict):
        return {k: _no_timing(v) for k, v in x.items()
                if k not in _TIMING and not k.endswith("_ms") and not k.startswith("wall")}  # fmt: skip
    if isinstance(x, list):
        return [_no_timing(v) for v in x]
    return x


def _canon(x) -> str:
    return json.dumps(_no_timing(x), sort_keys=True)


def test_real_episode_process_and_ray_agree(ray_head, tmp_path):
    """evaluate.run_one on a 1 m frontier episode: the same JSON and plot from both backends."""
    from scanbot_bringup.evaluate import run_one

    def jobs(out):
        (out / "episodes").mkdir(parents=True)
        (out / "trajectories").mkdir()
        # the job dict of evaluate.main (keep in step with it)
        return [{"id": f"small_100000_{m}_gt_realistic", "split": "small", "seed": 100000,
                 "scene": 100000, "scene_file": "", "method": m, "pose": "gt",
                 "sensor": "realistic", "budget": 1.0, "out": str(out)}
                for m in ("frontier", "random")]  # fmt: skip

    t0 = time.perf_counter()
    pool = run_jobs(jobs(tmp_path / "pool"), run_one, workers=2, progress=False)
    t_pool = time.perf_counter() - t0
    t0 = time.perf_counter()
    on_ray = run_jobs(jobs(tmp_path / "ray"), run_one, workers=2, backend="ray",
                      ray_address=ray_head, progress=False)  # fmt: skip
    t_ray = time.perf_counter() - t0
    assert len(pool) == len(on_ray) == 2
    assert _canon(pool) == _canon(on_ray)
    for r in pool:
        a = json.loads((tmp_path / "pool" / "episodes" / f"{r['id']}.json").read_text())
        b = json.loads((tmp_path / "ray" / "episodes" / f"{r['id']}.json").read_text())
        assert a["episode"] == r["id"] and a["termination"] == "budget_spent"
        assert _canon(a) == _canon(b)  # (NaN fields: compare the JSON text)
        png = [
            (tmp_path / d / "trajectories" / f"{r['id']}.png").read_bytes()
            for d in ("pool", "ray")
        ]
        assert png[0] == png[1] and png[0].startswith(b"\x89PNG")
    print(f"2 episodes: process pool {t_pool:.1f} s, ray {t_ray:.1f} s", file=sys.stderr)


# ------------------------------------------------------------------ failures


@pytest.mark.parametrize("backend", ["process", "ray"])
def test_failures_are_reported_after_all_ran(ray_head, tmp_path, capsys, backend):
    """…the same report from both backends (Ray: all jobs submitted at once, workers=0)."""
    jobs = [{"id": f"j{k}", "seed": k, "out": str(tmp_path)} for k in range(4)]
    jobs[1]["fail"] = True
    with pytest.raises(SystemExit, match="^1 episodes failed"):
        if backend == "process":
            run_jobs(jobs, draw, workers=2)
        else:
            run_jobs(jobs, draw, workers=0, backend="ray", ray_address=ray_head)
    err = capsys.readouterr().err
    assert "FAILED j1: ValueError('job j1 fails on purpose')" in err
    assert "3/4 episodes" in err
    assert _files(tmp_path) == {  # the other jobs ran, their files are the serial run's
        n: b for n, b in _files(_serial(tmp_path.parent / (tmp_path.name + "_ref"))).items()
        if not n.startswith("draws/j1.")
    }  # fmt: skip


def _serial(out: Path) -> Path:
    run_jobs([{"id": f"j{k}", "seed": k, "out": str(out)} for k in range(4)], draw, workers=1,
             progress=False)  # fmt: skip
    return out


def test_files_must_stay_inside_out(tmp_path, capsys):
    with pytest.raises(SystemExit):
        run_jobs([{"id": "x", "out": str(tmp_path / "o")}], _escape, workers=1, progress=False)
    assert "FAILED x: ValueError" in capsys.readouterr().err
    assert not (tmp_path / "evil.txt").exists()
    assert not (tmp_path / "o").exists()  # every entry is checked before any is written


def _escape(job):
    return {"id": job["id"], "files": {"ok.txt": "fine", "../evil.txt": "no"}}
