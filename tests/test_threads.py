"""The thread policy (flockenv.threads): one knob, one thread in workers, pools that spin
only briefly."""

from __future__ import annotations

import multiprocessing as mp
import os
import subprocess
import sys

import pytest

from flockenv import threads


@pytest.mark.parametrize("environ, expected", [
    ({}, (None, "every core")),
    ({"FLOCKENV_THREADS": "auto"}, (None, "every core")),
    ({"FLOCKENV_THREADS": "3"}, (3, "FLOCKENV_THREADS")),
    ({"FLOCKENV_THREADS": " 1 "}, (1, "FLOCKENV_THREADS")),
    ({"FLOCKENV_THREADS": "2", "OMP_NUM_THREADS": "1"}, (2, "FLOCKENV_THREADS")),
    ({"NUMBA_NUM_THREADS": "2", "OMP_NUM_THREADS": "1"}, (2, "NUMBA_NUM_THREADS")),
    ({"OMP_NUM_THREADS": "1"}, (1, "OMP_NUM_THREADS")),  # what Ray sets in its workers
])
def test_the_rules_in_order(environ, expected):
    assert threads.requested(environ) == expected


@pytest.mark.parametrize("value", ["0", "-1", "2.5", "many", "", "1e3", "True"])
def test_a_bad_thread_count_is_a_value_error_naming_the_variable(value):
    with pytest.raises(ValueError, match="FLOCKENV_THREADS must be a whole number"):
        threads.requested({"FLOCKENV_THREADS": value})


def _policy(_):
    import flockenv.jit  # noqa: F401  (what an env in a worker imports)
    from flockenv import threads as t

    return t.count(), t.describe()


def test_a_child_process_takes_one_thread():
    with mp.get_context("spawn").Pool(1) as pool:
        (n, why), = pool.map(_policy, [0])
    assert n == 1 and "child process" in why


def _run(code: str, **env) -> str:
    environ = {k: v for k, v in os.environ.items()
               if k not in ("FLOCKENV_THREADS", "NUMBA_NUM_THREADS", "OMP_NUM_THREADS",
                            "OMP_WAIT_POLICY", "GOMP_SPINCOUNT", "KMP_BLOCKTIME")}
    return subprocess.run([sys.executable, "-c", code], env={**environ, **env}, check=True,
                          capture_output=True, text=True).stdout.strip()


SHOW = ("import os, flockenv.jit; from flockenv import threads; "
        "print(threads.count(), os.environ.get('OMP_WAIT_POLICY'), "
        "os.environ.get('GOMP_SPINCOUNT'), threads.describe())")


def test_pools_spin_briefly_then_sleep_and_the_user_chooses_otherwise():
    cores = len(os.sched_getaffinity(0))
    out = _run("import flockenv; import torch; " + SHOW)
    assert out.startswith(f"{cores} None {threads.SPIN} ")
    assert _run(SHOW, OMP_WAIT_POLICY="ACTIVE").startswith(f"{cores} ACTIVE None")
    assert _run(SHOW, GOMP_SPINCOUNT="0").startswith(f"{cores} None 0")
    assert _run(SHOW, FLOCKENV_THREADS="1").startswith(f"1 None {threads.SPIN}")


def test_openmp_started_before_flockenv_means_one_thread():
    # torch imported first starts an OpenMP runtime whose threads spin between loops
    out = _run("import torch; torch.ones(2) + 1; " + SHOW)
    assert out.startswith("1 None") and "import flockenv first" in out
    # told to wait passively, the same order keeps every core
    cores = len(os.sched_getaffinity(0))
    assert _run("import torch; " + SHOW, OMP_WAIT_POLICY="PASSIVE").startswith(f"{cores} ")


def test_the_suite_itself_runs_the_loops_across_cores():
    import numba

    if len(os.sched_getaffinity(0)) > 1 and "NUMBA_NUM_THREADS" not in os.environ:
        assert threads.count() == numba.config.NUMBA_DEFAULT_NUM_THREADS > 1, threads.describe()


def test_a_ray_worker_takes_the_cpus_its_task_asked_for():
    ray = pytest.importorskip("ray")
    if ray.is_initialized():
        pytest.skip("a Ray instance is already running")

    @ray.remote
    def policy():  # defined here: the worker cannot import the test module
        import flockenv.jit  # noqa: F401
        from flockenv import threads as t

        return t.count(), t.describe()

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        n, why = ray.get(policy.remote())
    finally:
        ray.shutdown()
    assert n == 1 and "OMP_NUM_THREADS" in why


FLY = ("import torch; torch.set_num_threads(2); import flockenv; "
       "from flockenv.training.policy import load_policy; "
       "load_policy('pretrained', flockenv.make_config('flocking', obs_contract=True)); "
       "print(torch.get_num_threads())")


def test_a_model_loaded_to_fly_runs_on_one_torch_thread():
    assert _run(FLY).splitlines()[-1] == "1"


def test_a_model_loaded_to_fly_takes_the_threads_the_policy_was_given():
    cores = len(os.sched_getaffinity(0))
    assert _run(FLY, FLOCKENV_THREADS="2").splitlines()[-1] == str(min(2, cores))


def test_torch_takes_the_callers_count_at_most_the_cores():
    cores = len(os.sched_getaffinity(0))
    out = _run("import torch, flockenv; from flockenv import threads; "
               "print(threads.limit_torch(1), torch.get_num_threads(), "
               "threads.limit_torch(64), torch.get_num_threads(), threads.limit_torch())",
               FLOCKENV_THREADS="64")
    assert out.split() == ["1", "1", str(cores), str(cores), str(cores)]


@pytest.mark.parametrize("value", [0, -1, 2.0, True, "2"])
def test_a_bad_torch_thread_count_is_a_value_error_naming_threads(value):
    with pytest.raises(ValueError, match=r"threads must be an integer >= 1"):
        threads.limit_torch(value)


def test_training_gives_torch_at_most_the_cores(tmp_path):
    torch = pytest.importorskip("torch")
    from flockenv.training.train import TrainArgs, train

    before = torch.get_num_threads()
    try:
        train(TrainArgs(timesteps=160, num_envs=1, n_steps=16, batch_size=160, n_epochs=1,
                        threads=64, out=str(tmp_path / "run"), progress=False,
                        overrides={"n_agents": 10, "max_seconds": 4.0}))
        assert torch.get_num_threads() == len(os.sched_getaffinity(0))
    finally:
        torch.set_num_threads(before)


def test_flying_without_a_learned_model_never_imports_torch():
    out = _run("import sys, flockenv; from flockenv.training.policy import load_policy; "
               "from flockenv.evaluation.compare import compare; "
               "cfg = flockenv.make_config('flocking', n_agents=4, max_seconds=1.0); "
               "policy = load_policy('vasarhelyi', cfg); env = flockenv.parallel_env(config=cfg); "
               "obs, _ = env.reset(seed=0); env.step(policy.act(obs)); "
               "print(sorted(m for m in sys.modules if m.split('.')[0] == 'torch'))")
    assert out.splitlines()[-1] == "[]"
