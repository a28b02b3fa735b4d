"""Fits and measurements as tasks on a real Dask `LocalCluster` (worker processes, not a
mock): the same records and files as in this process, a killed worker's task run again, bad
data failing the run with its own error, Ctrl-C leaving no process behind, an unreachable
scheduler refused."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

from brdf import MODELS
from brdf.errors import DataFormatError, InvalidParameterError
from brdf.samples import HEMISPHERE_PAIR_MEASURE, Samples, write_samples
from cli import main
from fitting import FitOptions, fit_many
from studies.cluster import data_specs, fit_many_distributed, open_client, use_caches
from studies.cluster import tasks as cluster_tasks

MODEL_NAMES = ("lambert", "blinn-phong")
OPTIONS = FitOptions(solver="gauss-newton", restarts=0)  # quick to compile


def blinn_phong_samples(name: str, exponent: float, n: int = 1500) -> Samples:
    """A Blinn-Phong material at `n` scattered pairs, uniform over both hemispheres, the
    same pairs for every material (so that each model compiles once)."""
    rng = np.random.default_rng(0)
    u = rng.random((2, n, 2))
    cos_t, phi = u[..., 0], 2 * np.pi * u[..., 1]
    sin_t = np.sqrt(1 - cos_t**2)
    wi, wo = np.stack([sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t], axis=-1)
    params = {"kd": [0.3, 0.2, 0.1], "ks": [0.4, 0.4, 0.3], "exponent": exponent}
    values = MODELS["blinn-phong"].evaluate(params, wi, wo)
    weights = np.full(n, HEMISPHERE_PAIR_MEASURE / n)
    return Samples(wi, wo, values, weights, {"material": name})


def without_times(records) -> list[dict]:
    """Records less their wall times (``*_s``), the part that differs between runs."""
    return [{k: v for k, v in r.to_record().items() if not k.endswith("_s")} for r in records]


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    """The suite's private compilation cache (`tests/conftest.py`), given to the workers."""
    return tmp_path_factory.getbasetemp() / "cache" / "brdf-fit"


@pytest.fixture(scope="module")
def client():
    """Two local workers; closing them gives this process's environment back as it was
    (Dask's nannies set their workers' variables here)."""
    names = ("MALLOC_ARENA_MAX", "PYTHONHASHSEED")
    before = {name: os.environ.get(name) for name in names}
    with open_client(workers=2) as client:
        client.wait_for_workers(2, timeout=60)
        yield client
    assert {name: os.environ.get(name) for name in names} == before


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    """Six small data sets: three as (name, samples) arrays, three as .npz paths."""
    folder = tmp_path_factory.mktemp("datasets")
    items = []
    for i, exponent in enumerate((20.0, 60.0, 150.0, 400.0, 35.0, 90.0)):
        samples = blinn_phong_samples(f"bp-{exponent:g}", exponent)
        if i % 2:
            path = folder / f"bp-{exponent:g}.npz"
            write_samples(samples, path)
            items.append(str(path))
        else:
            items.append((samples.metadata["material"], samples))
    return items


@pytest.fixture(scope="module")
def in_process(datasets, cache_dir):
    """The in-process fits, compiled into the cache the workers then find warm."""
    from scenes.sources import load_data

    use_caches(cache_dir)
    pairs = [item if isinstance(item, tuple) else load_data(item) for item in datasets]
    return fit_many(pairs, MODEL_NAMES, OPTIONS)


def test_fit_many_distributed_equals_in_process_and_survives_a_killed_worker(
    client, cache_dir, datasets, in_process
):
    """Arrays and paths alike give the in-process records to the last digit, in the same
    order, and the workers compile nothing this process has compiled (registry models, as
    the CLI passes them, reach the workers' caches); then, with one worker SIGKILLed while
    it runs a task, no record is lost or duplicated (the scheduler runs that task again on
    the other worker)."""
    compiled = set((cache_dir / "jax").iterdir())
    models = [MODELS[name] for name in MODEL_NAMES]
    got = fit_many_distributed(datasets, models, OPTIONS, client=client, cache_dir=cache_dir)
    assert without_times(got) == without_times(in_process)
    # a solver taken from the traced-solver cache runs as `jit_call`; one traced again on a
    # worker would be compiled under its own name (small helpers this process had compiled
    # in memory before the cache was on may be compiled there, and do not count)
    added = {path.name for path in set((cache_dir / "jax").iterdir()) - compiled}
    assert not [name for name in added if "solve" in name], added

    killed = []

    def kill_a_busy_worker(result) -> None:
        busy = [address for address, keys in client.processing().items() if keys]
        if killed or not busy:
            return
        pid = client.run(os.getpid, workers=[busy[0]])[busy[0]]
        os.kill(pid, signal.SIGKILL)
        killed.append(pid)

    again = fit_many_distributed(
        datasets, MODEL_NAMES, OPTIONS, client=client, cache_dir=cache_dir,
        progress=kill_a_busy_worker,
    )  # fmt: skip
    assert killed, "no worker was busy when the first result came back"
    assert without_times(again) == without_times(in_process)


def test_bad_data_fails_the_run_with_its_own_error(client, cache_dir, datasets, tmp_path):
    broken = tmp_path / "broken.npz"
    broken.write_bytes(b"PK\x03\x04 not a zip archive")
    with pytest.raises(DataFormatError, match="broken.npz"):
        fit_many_distributed([*datasets[:2], str(broken), *datasets[2:]], MODEL_NAMES,
                             OPTIONS, client=client, cache_dir=cache_dir)  # fmt: skip
    deadline = time.monotonic() + 10
    while client.run_on_scheduler(lambda dask_scheduler: len(dask_scheduler.tasks)):
        assert time.monotonic() < deadline, "tasks left on the scheduler after the failure"
        time.sleep(0.1)


def test_cli_fit_on_a_scheduler_writes_the_in_process_records(
    client, datasets, in_process, tmp_path, capsys
):
    """The files read by the workers, or here and sent as arrays (--send-data)."""
    paths = [item for item in datasets if isinstance(item, str)]
    names = {Path(p).stem for p in paths}
    expected = [r for r in without_times(in_process) if r["material"] in names]
    for extra in ([], ["--send-data"]):
        out = tmp_path / f"out{len(extra)}"
        code = main(["fit", *paths, "--models", ",".join(MODEL_NAMES), "--solver", "gauss-newton",
                     "--restarts", "0", "--scheduler", client.scheduler.address,
                     "--out-dir", str(out), "--quiet", *extra])  # fmt: skip
        assert code == 0, capsys.readouterr().err
        records = json.loads((out / "params.json").read_text())
        assert [{k: v for k, v in r.items() if not k.endswith("_s")} for r in records] == expected


def test_cli_synth_many_on_a_scheduler_writes_the_in_process_files(client, tmp_path, capsys):
    """Materials measured on the workers come back as arrays and are written here, byte for
    byte as an in-process run writes them."""
    args = ["synth", "white-diffuse", "gold", "--samples", "64", "--seed", "4"]
    assert main([*args, "--out-dir", str(tmp_path / "here")]) == 0
    assert main([*args, "--out-dir", str(tmp_path / "there"),
                 "--scheduler", client.scheduler.address]) == 0  # fmt: skip
    printed = capsys.readouterr().out.splitlines()
    assert sorted(printed[2:]) == sorted(line.replace("here", "there") for line in printed[:2])
    for name in ("white-diffuse.npz", "gold.npz"):
        assert (tmp_path / "there" / name).read_bytes() == (tmp_path / "here" / name).read_bytes()
    assert main([*args, "--out", str(tmp_path / "one.npz")]) == 2
    assert "use --out-dir" in capsys.readouterr().err


def test_data_specs_expand_folders_and_patterns(tmp_path):
    for name in ("b.binary", "a.binary", "a.binary.json", "c.npz"):
        (tmp_path / name).write_bytes(b"")
    (tmp_path / "empty").mkdir()
    a, b, c = (str(tmp_path / n) for n in ("a.binary", "b.binary", "c.npz"))
    assert data_specs([str(tmp_path), "gold"]) == [a, b, "gold"]
    assert data_specs([str(tmp_path / "*.npz"), str(tmp_path / "[ab].binary")]) == [c, a, b]
    assert data_specs(['{"type": "diffuse", "reflectance": [0.5]}']) == [
        '{"type": "diffuse", "reflectance": [0.5]}'
    ]
    with pytest.raises(InvalidParameterError, match="no file matches"):
        data_specs([str(tmp_path / "*.exr")])
    with pytest.raises(InvalidParameterError, match="no .binary file"):
        data_specs([str(tmp_path / "empty")])


def test_cli_unreachable_scheduler_is_one_line_and_exit_2(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(cluster_tasks, "CONNECT_TIMEOUT_S", 1.0)
    start = time.monotonic()
    code = main(["fit", "gold", "--scheduler", "tcp://127.0.0.1:9", "--out-dir",
                 str(tmp_path / "out")])  # fmt: skip
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert err.startswith("brdf-fit fit: error: --scheduler tcp://127.0.0.1:9: cannot reach")
    assert time.monotonic() - start < 10
    assert not (tmp_path / "out").exists()


def busy(process: psutil.Process) -> bool:
    """Whether a worker process has run for longer than starting takes (its task imports
    JAX and Mitsuba)."""
    try:
        return sum(process.cpu_times()[:2]) > 2.0
    except psutil.NoSuchProcess:
        return False


def test_cli_interrupt_cancels_and_leaves_no_process(tmp_path):
    """SIGINT to `brdf-fit fit --workers 1` mid-run: exit 130, no tables, and none of the
    processes it started (workers, their helpers) outlives it."""
    out = tmp_path / "out"
    # full tables, each measured and fitted by two models: the run outlasts the interrupt
    command = [sys.executable, "-m", "cli", "fit", "--catalog", "--models", "lambert,ggx",
               "--workers", "1", "--out-dir", str(out)]  # fmt: skip
    # as from a user's terminal: SIGINT neither ignored (a suite started in the background
    # of a non-interactive shell ignores it, and an ignored signal stays ignored across
    # exec) nor blocked, and without the XLA flags another test of this process set
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    handler = signal.signal(signal.SIGINT, signal.default_int_handler)
    mask = signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    try:
        process = subprocess.Popen(command, stderr=subprocess.PIPE, text=True, env=env)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        signal.signal(signal.SIGINT, handler)
    parent = psutil.Process(process.pid)
    started: dict[int, psutil.Process] = {}
    deadline = time.monotonic() + 60
    while not any(busy(p) for p in started.values()):  # a worker in its first task
        assert time.monotonic() < deadline and process.poll() is None, "no task started"
        started.update({p.pid: p for p in parent.children(recursive=True)})
        time.sleep(0.2)
    started.update({p.pid: p for p in parent.children(recursive=True)})
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 130, err
    assert err.strip().splitlines() == ["brdf-fit fit: interrupted"]
    assert not (out / "params.json").exists()
    gone, alive = psutil.wait_procs(list(started.values()), timeout=10)
    assert not alive, f"left running: {[p.pid for p in alive]}"


def report_files(folder: Path) -> dict[str, bytes]:
    """A report's files but its pages (they print the measured times)."""
    return {
        path.relative_to(folder).as_posix(): path.read_bytes()
        for path in sorted(folder.rglob("*"))
        if path.is_file() and path.suffix not in (".html", ".md") or path.name == "errors.md"
    }


def test_cli_report_on_a_scheduler_writes_the_in_process_files(client, tmp_path, capsys):
    """One task per material: the same fits (wall times aside), metric losses, figures and
    renders, byte for byte, written here from what the worker sends back."""
    args = ["report", "--materials", "gold", "--models", "lambert", "--stride", "15",
            "--scene", "three-lights", "--spp", "2", "--resolution", "16x16",
            "--lobe-scale", "linear", "--quiet"]  # fmt: skip
    here, there = tmp_path / "here", tmp_path / "there"
    assert main([*args, "--out-dir", str(here)]) == 0, capsys.readouterr().err
    assert main([*args, "--out-dir", str(there), "--scheduler", client.scheduler.address]) == 0
    ours, theirs = report_files(here), report_files(there)
    assert sorted(theirs) == sorted(ours)
    assert "renders/gold/three-lights.compare.png" in theirs
    for name in ("params.json", "renders/errors.json"):  # records with their wall times
        records = [json.loads(files.pop(name)) for files in (ours, theirs)]
        timeless = [[{k: v for k, v in r.items() if not k.endswith("_s")} for r in rs]
                    for rs in records]  # fmt: skip
        assert timeless[1] == timeless[0]
    for name in ("params.csv", "renders/errors.md"):
        ours.pop(name), theirs.pop(name)
    assert theirs == ours


def test_catalog_bench_runs_as_tasks_timed_on_the_workers(client, cache_dir, capsys):
    """The catalog run of `bench --scheduler`, one task per material; `--no-catalog` with a
    cluster is refused (the timings of the models stay in this process)."""
    from studies.cluster import run_catalog_bench_distributed

    record = run_catalog_bench_distributed(["white-diffuse", "gold"], ["lambert"], client=client,
                                           stride=15, cache_dir=cache_dir)  # fmt: skip
    assert (record.tasks, record.fits, record.converged, record.workers) == (2, 2, 2, 2)
    assert 0 < record.task_cpu_s and 0 < record.synthesis_s < record.task_wall_s
    assert main(["bench", "--no-catalog", "--workers", "2"]) == 2
    assert "drop --no-catalog" in capsys.readouterr().err


def test_report_and_bench_modules_import_no_dask():
    """Dask loads only when a client is opened (`open_client`, the same path as `fit`'s,
    whose in-process run `tests/cli/test_startup.py` checks)."""
    probe = (
        "import sys, cli.cmd_report, cli.cmd_bench, studies.cluster.reports, "
        "studies.cluster.bench\nprint(sorted(m for m in ('dask', 'distributed') if m in sys.modules))"
    )
    result = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                            timeout=120)  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert result.stdout.splitlines()[-1] == "[]"


def test_fit_texels_as_tile_tasks_equals_in_process(client, cache_dir):
    """`fit-svbrdf`'s tiles as tasks (`tile_mapper`): the maps of an in-process fit, to the
    last digit, in tile order, the tiles' progress counted as they complete. (Lambert, whose
    kernels compile fastest: the tasks run the same `fit_tile` whatever the model.)"""
    from fitting.texel_tiles import fit_texels
    from fitting.texels import TexelOptions
    from studies.cluster import tile_mapper

    rng = np.random.default_rng(3)
    size, count = 5, 12
    texel = np.repeat(np.arange(size * size - 2), count)  # two texels without samples
    wi, wo = (rng.normal(size=(texel.size, 3)) for _ in range(2))
    for w in (wi, wo):
        w[:, 2] = np.abs(w[:, 2]) + 0.3
        w /= np.linalg.norm(w, axis=1, keepdims=True)
    albedo = np.repeat(rng.uniform(0.1, 0.9, (size * size - 2, 3)), count, axis=0)
    y = albedo / np.pi * wi[:, 2:3] * rng.uniform(0.95, 1.05, (texel.size, 1))
    arrays = (texel, wi, wo, y, np.ones(texel.size), size)
    options = TexelOptions(compile="quick", chunk=6)
    use_caches(cache_dir)  # compiled here, loaded there
    here = fit_texels("lambert", *arrays, options)
    done = []
    there = fit_texels("lambert", *arrays, options, progress=lambda k, n: done.append((k, n)),
                       map_tiles=tile_mapper(client, cache_dir=cache_dir))  # fmt: skip
    assert done == [(k, 4) for k in range(1, 5)]
    assert here.status_counts()["undetermined"] == 2
    for name in ("normal", "loss", "energy", "count", "steps", "status", "z"):
        np.testing.assert_array_equal(getattr(there, name), getattr(here, name), err_msg=name)
    for key in here.params:
        np.testing.assert_array_equal(there.params[key], here.params[key], err_msg=key)
        np.testing.assert_array_equal(there.stderr[key], here.stderr[key], err_msg=key)


def test_cli_fit_svbrdf_basis_on_a_cluster_is_refused(tmp_path, capsys):
    code = main(["fit-svbrdf", "light_00.exr", "--basis", "2", "--workers", "2",
                 "--out-dir", str(tmp_path / "out")])  # fmt: skip
    assert code == 2
    assert "--basis fits run in this process" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
