"""Distributed runs on Ray: the task map and RLlib PPO training, on a Ray head started here.

The module fixture starts a one-node cluster with the ``ray start --head`` command line (its
own ports and temporary folder, 2 CPUs, token authentication with a token made for it) and
stops exactly the processes it started. Commands that start a local Ray instance or join a
cluster run in child processes with a home folder of their own, empty or holding a token.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

# Keep the test cluster on loopback: with cluster mode off, Ray binds its node to 127.0.0.1
# instead of the machine's routable address (read when Ray is imported).
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
ray = pytest.importorskip("ray")

from agents import ray_commands  # noqa: E402
from agents.rllib import (  # noqa: E402
    MaskedObservation,
    RLlibPPOSettings,
    load_rllib_config,
    rllib_policy,
    train_rllib,
)
from planner import distributed  # noqa: E402
from planner.distributed import connect, disconnect, distributed_map, ray_map  # noqa: E402

from home_folder import RAY_HOME_ENTRIES, changes, listing  # noqa: E402
from repo_paths import AGENT_CONFIGS, REPO  # noqa: E402

# the functions mapped below live in this test module, which the workers cannot import
ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])

HEAD_START_S = 120
HEAD_STOP_S = 5
CHILD_S = 300  # a child process that starts or joins Ray
#: where Ray looks for its authentication mode and token, besides ``~/.ray/auth_token``
RAY_AUTH_ENV_VARS = ("RAY_AUTH_MODE", "RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH")
TINY_PPO = {
    "n_timesteps": 256,
    "env_kwargs": {"object": "b", "max_episode_steps": 16, "success_bonus": 5.0},
    "num_env_runners": 1,
    "num_envs_per_env_runner": 2,
    "train_batch_size": 128,
    "minibatch_size": 64,
    "num_epochs": 1,
    "fcnet_hiddens": [32, 32],
    "checkpoint_every": 1,
}


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _ray_executable() -> str:
    beside = Path(sys.executable).with_name("ray")
    return str(beside) if beside.is_file() else "ray"


def _stop_group(pgid: int) -> None:
    """SIGTERM to the process group the head was started in, SIGKILL what is left after a while."""
    try:
        os.killpg(pgid, signal.SIGTERM)
    except ProcessLookupError:
        return
    deadline = time.monotonic() + HEAD_STOP_S
    while time.monotonic() < deadline:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return
        time.sleep(0.2)
    with contextlib.suppress(ProcessLookupError):
        os.killpg(pgid, signal.SIGKILL)


def _refresh_ray_auth() -> None:
    """Make Ray in this process read its authentication mode and token from the environment
    again (it reads the mode once, when first asked, and keeps the token it loaded)."""
    from ray._private.authentication_test_utils import reset_auth_token_state

    reset_auth_token_state()


def _short_temp_dir() -> str:
    return tempfile.mkdtemp(prefix="ray", dir="/tmp")  # short: Ray's socket paths must fit 107 bytes


@pytest.fixture(scope="module")
def cluster_token():
    """The token of the module's test cluster (Ray's format: 32 random bytes in hex)."""
    return secrets.token_hex(32)


@pytest.fixture(scope="module")
def ray_cluster(cluster_token):
    """A Ray head node on this machine with token authentication, joined by this process with
    the cluster's token in ``RAY_AUTH_TOKEN`` (ahead of any ``~/.ray/auth_token``); yields its address."""
    port = _free_port()
    temp_dir = _short_temp_dir()
    command = [
        _ray_executable(), "start", "--head", "--node-ip-address=127.0.0.1", f"--port={port}", "--num-cpus=2",
        "--include-dashboard=false", "--disable-usage-stats", f"--temp-dir={temp_dir}",
        f"--ray-client-server-port={_free_port()}", f"--dashboard-port={_free_port()}",
        f"--dashboard-agent-listen-port={_free_port()}", f"--object-store-memory={256 * 2**20}",
    ]
    auth = {"RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": cluster_token}
    env = {name: value for name, value in os.environ.items() if name != "RAY_AUTH_TOKEN_PATH"}
    env.update(auth, RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER="0")
    head = subprocess.Popen(command, env=env, start_new_session=True, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    with pytest.MonkeyPatch.context() as mp:
        try:
            output, _ = head.communicate(timeout=HEAD_START_S)
            if head.returncode != 0:
                pytest.fail(f"ray start --head failed ({head.returncode}):\n{output}")
            address = f"127.0.0.1:{port}"
            disconnect()
            for name, value in auth.items():
                mp.setenv(name, value)
            mp.delenv("RAY_AUTH_TOKEN_PATH", raising=False)
            _refresh_ray_auth()
            connect(address)
            yield address
        finally:
            disconnect()
            _stop_group(head.pid)
            shutil.rmtree(temp_dir, ignore_errors=True)
            mp.undo()
            _refresh_ray_auth()


# -- pure functions mapped over work items ---------------------------------------------------
def _random_masked_rollout(seed: int) -> tuple[int, float, float, int, float]:
    """A seeded episode of uniformly random feasible actions: (seed, return, cost, steps, θ)."""
    import micromanip_env  # noqa: F401

    env = gym.make("MicroHand-v0", object="b", max_episode_steps=24)
    rng = np.random.default_rng(seed)
    _, info = env.reset(seed=seed)
    total, steps, done = 0.0, 0, False
    while not done:
        action = int(rng.choice(np.flatnonzero(info["action_mask"])))
        _, reward, terminated, truncated, info = env.step(action)
        total, steps, done = total + float(reward), steps + 1, terminated or truncated
    return seed, total, float(info["cost_so_far"]), steps, float(info["theta"])


def _slow_square(value: int, delay_s: float) -> int:
    time.sleep(delay_s)
    return value * value


def _fails_on_three(value: int) -> int:
    if value == 3:
        raise ValueError("three is not allowed")
    return value


# -- the task map ----------------------------------------------------------------------------
def test_distributed_map_without_ray_address_runs_here():
    items = [(2, 3), (3, 2), (5, 0)]
    assert distributed_map(pow, items, None, progress=False, star=True) == [8, 9, 1]
    assert distributed_map(abs, [-1, 2, -3], progress=False) == [1, 2, 3]


def test_ray_map_equals_the_plain_map(ray_cluster):
    seeds = list(range(12))
    expected = list(map(_random_masked_rollout, seeds))
    assert ray_map(_random_masked_rollout, seeds, ray_cluster, progress=False) == expected
    assert distributed_map(_random_masked_rollout, seeds, ray_cluster, progress=False, chunksize=5) == expected
    assert len({row[1:] for row in expected}) > 1  # the seeds really give different episodes


def test_ray_map_keeps_the_input_order(ray_cluster):
    # later items finish first; the results still follow the items
    items = [(value, 0.05 * (8 - value)) for value in range(8)]
    assert ray_map(_slow_square, items, ray_cluster, progress=False, star=True) == [v * v for v in range(8)]
    assert ray_map(_slow_square, [], ray_cluster) == []


def test_ray_map_reraises_the_first_error(ray_cluster):
    with pytest.raises(ValueError, match="three is not allowed"):
        ray_map(_fails_on_three, range(6), ray_cluster, progress=False)


def test_ray_map_validates_its_arguments():
    with pytest.raises(ValueError, match="chunksize must be an integer ≥ 1"):
        ray_map(abs, [1], chunksize=0)
    with pytest.raises(ValueError, match="num_cpus must be > 0"):
        ray_map(abs, [1], num_cpus=0)


def test_missing_ray_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(ModuleNotFoundError, match=r"pip install 'microhand\[ray\]'"):
        distributed.require_ray()
    with pytest.raises(ModuleNotFoundError, match="microhand"):
        distributed_map(abs, [1], "local")


# -- tokens and the home folder --------------------------------------------------------------
#: a command's use of Ray in a child process: connect, map, disconnect; prints what it saw
CHILD_SCRIPT = textwrap.dedent("""
    import json, os, sys
    from planner.distributed import connect, disconnect, ray_map
    connect(sys.argv[1], num_cpus=1)
    token_during = os.environ.get("RAY_AUTH_TOKEN")
    squares = ray_map(pow, [(2, 2), (3, 2), (4, 2)], sys.argv[1], progress=False, star=True)
    disconnect()
    print(json.dumps({"squares": squares, "token_during": token_during,
                      "token_after": os.environ.get("RAY_AUTH_TOKEN")}))
""")


def _run_child(address: str, home: Path) -> subprocess.CompletedProcess:
    """Run :data:`CHILD_SCRIPT` with ``home`` as its home folder, Ray's temporary folder in a
    fresh folder, and none of this process's Ray address, authentication mode or token."""
    temp_dir = _short_temp_dir()
    env = {name: value for name, value in os.environ.items() if name not in (*RAY_AUTH_ENV_VARS, "RAY_ADDRESS")}
    env.update(HOME=str(home), RAY_TMPDIR=temp_dir, RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER="0",
               PYTHONPATH=os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")])))
    try:
        return subprocess.run([sys.executable, "-c", CHILD_SCRIPT, address], env=env, capture_output=True,
                              text=True, timeout=CHILD_S, cwd=home)
    finally:
        shutil.rmtree(temp_dir, ignore_errors=True)


def _child_result(child: subprocess.CompletedProcess) -> dict:
    assert child.returncode == 0, child.stderr[-4000:]
    return json.loads(child.stdout.strip().splitlines()[-1])


def _write_token(home: Path, token: str) -> Path:
    """``~/.ray/auth_token`` as ``ray get-auth-token --generate`` writes it (folder 0700, file 0600)."""
    path = home / ".ray" / "auth_token"
    path.parent.mkdir(mode=0o700, parents=True)
    path.write_text(token)
    path.chmod(0o600)
    return path


@pytest.fixture(params=["fresh", "with a token"])
def home(request, tmp_path):
    """A home folder of a child process: empty, or holding ``~/.ray/auth_token``."""
    home = tmp_path / "home"
    home.mkdir()
    if request.param == "with a token":
        _write_token(home, secrets.token_hex(32))
    return home


def test_a_local_instance_leaves_the_home_folder_as_it_was(home):
    """``--ray`` alone: the instance runs with token authentication and writes no token file;
    it takes the home's token when there is one, else one for this process only."""
    before = listing(home)
    had_token = (home / ".ray" / "auth_token").is_file()
    assert len(before) == (2 if had_token else 0)  # .ray and .ray/auth_token
    result = _child_result(_run_child("local", home))
    assert result["squares"] == [4, 9, 16]
    assert changes(before, listing(home)) == []
    if had_token:
        assert result["token_during"] is None  # Ray read ~/.ray/auth_token
    else:
        assert len(result["token_during"]) == 64  # 32 random bytes in hex, in the environment only
    assert result["token_after"] is None  # disconnect() took it back


def test_joining_a_token_cluster_takes_the_users_token(ray_cluster, cluster_token, tmp_path):
    home = tmp_path / "home"
    _write_token(home, cluster_token)
    before = listing(home)
    result = _child_result(_run_child(ray_cluster, home))
    assert result["squares"] == [4, 9, 16]
    assert result["token_during"] is None and result["token_after"] is None  # the file's token did it
    assert changes(before, listing(home)) == [] and len(before) == 2


def test_joining_a_token_cluster_without_its_token_says_where_it_goes(ray_cluster, tmp_path):
    home = tmp_path / "home"
    home.mkdir()
    child = _run_child(ray_cluster, home)
    assert child.returncode != 0
    message = child.stderr.strip().splitlines()[-1]
    assert message.startswith(f"ConnectionError: cannot join the Ray cluster at '{ray_cluster}'")
    for where in ("RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH", "~/.ray/auth_token", "ray get-auth-token",
                  "RAY_AUTH_MODE=disabled"):
        assert where in message
    assert listing(home) == {}  # joining makes no token up


def test_the_home_listing_sees_what_ray_writes(tmp_path):
    """The control of the session's home check (``tests/conftest.py``): a token or a
    ``ray_results`` folder written during the session is reported."""
    before = listing(tmp_path)
    _write_token(tmp_path, "0" * 64)
    (tmp_path / "ray_results" / "2026-01-01_00-00-00abc").mkdir(parents=True)
    assert changes(before, listing(tmp_path)) == [
        "added .ray", "added .ray/auth_token", "added ray_results", "added ray_results/2026-01-01_00-00-00abc",
    ]
    (tmp_path / "ray_results" / "2026-01-01_00-00-00abc" / "result.json").write_text("{}")
    (tmp_path / "elsewhere").mkdir()
    ray_entries = {".ray", ".ray/auth_token", "ray_results", "ray_results/2026-01-01_00-00-00abc"}
    assert set(listing(tmp_path, RAY_HOME_ENTRIES, depth=2)) == ray_entries  # the user's home, in short
    assert set(listing(tmp_path, RAY_HOME_ENTRIES)) == {*ray_entries, "ray_results/2026-01-01_00-00-00abc/result.json"}
    token = tmp_path / ".ray" / "auth_token"
    after = listing(tmp_path)
    token.write_text("1" * 64)
    assert changes(after, listing(tmp_path)) == ["changed .ray/auth_token"]
    token.unlink()
    assert changes(after, listing(tmp_path)) == ["removed .ray/auth_token"]


# -- configuration ---------------------------------------------------------------------------
def _write_config(tmp_path: Path, entry: dict, env_id: str = "MicroHand-v0") -> Path:
    path = tmp_path / "rllib_ppo.yaml"
    path.write_text(yaml.safe_dump({env_id: entry}))
    return path


def test_shipped_config_loads():
    settings = load_rllib_config(AGENT_CONFIGS / "rllib_ppo.yaml")
    assert settings.env_id == "MicroHand-v0"
    assert settings.n_timesteps == 300_000 and settings.fcnet_hiddens == (256, 256)
    env_config = settings.environment_config()
    assert env_config["env_id"] == "MicroHand-v0" and env_config["config"]["max_episode_steps"] == 16


def test_config_rejects_unknown_keys(tmp_path):
    path = _write_config(tmp_path, {**TINY_PPO, "learning_rate": 0.1})
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['learning_rate'\].*known keys: \[.*'lr'"):
        load_rllib_config(path)
    with pytest.raises(ValueError, match="unknown environment id 'CartPole-v1'"):
        load_rllib_config(_write_config(tmp_path, TINY_PPO, env_id="CartPole-v1"))
    with pytest.raises(ValueError, match="minibatch_size 256 exceeds train_batch_size 128"):
        RLlibPPOSettings(train_batch_size=128, minibatch_size=256)
    with pytest.raises(ValueError, match="unknown MicroHandConfig key"):
        RLlibPPOSettings(env_kwargs={"colour": "red"}).environment_config()


def test_masked_observation_carries_the_mask():
    import micromanip_env  # noqa: F401

    env = MaskedObservation(gym.make("MicroHand-v0", object="b"))
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert obs["observations"].shape == (27,)
    np.testing.assert_array_equal(obs["action_mask"], info["action_mask"].astype(np.float32))
    obs, *_, info = env.step(int(np.flatnonzero(info["action_mask"])[0]))
    np.testing.assert_array_equal(obs["action_mask"], info["action_mask"].astype(np.float32))


def test_train_rllib_is_registered_as_a_command():
    import argparse

    parser = argparse.ArgumentParser()
    commands = parser.add_subparsers(dest="command")
    ray_commands.register(commands, None)
    args = parser.parse_args(["train-rllib", "c.yaml", "--ray", "--timesteps", "100", "--seed", "3"])
    assert (args.ray, args.timesteps, args.seed, args.out) == ("local", 100, 3, None)
    args = parser.parse_args(["train-rllib", "c.yaml", "--ray", "head:6379"])
    assert args.ray == "head:6379" and args.handler is ray_commands._train_rllib_command
    assert parser.parse_args(["train-rllib", "c.yaml"]).ray is None


# -- RLlib PPO -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def tiny_run(ray_cluster, tmp_path_factory):
    pytest.importorskip("torch")
    folder = tmp_path_factory.mktemp("rllib")
    config = _write_config(folder, TINY_PPO)
    return config, train_rllib(config, seed=0, address=ray_cluster, out=folder / "run", progress=False)


def test_train_rllib_end_to_end(tiny_run):
    _, run = tiny_run
    assert [point.iteration for point in run.curve] == [1, 2]
    last = run.curve[-1]
    assert last.env_steps >= TINY_PPO["n_timesteps"] and last.episodes > 0
    for value in (last.episode_return_mean, last.episode_len_mean, last.success_rate, last.policy_loss,
                  last.vf_loss, last.entropy):
        assert math.isfinite(value)
    assert all(point.infeasible_actions == 0 for point in run.curve)  # the mask held on every step
    assert (run.out / "curve.csv").read_text().splitlines()[0].startswith("iteration,env_steps,episodes")
    assert (run.out / "curve.json").is_file()
    assert (run.checkpoint / "rllib_checkpoint.json").is_file()
    assert (run.out / "checkpoints" / "iter_000001").is_dir()
    # nothing else: RLlib's log folder went into the run folder and was removed there, empty
    assert sorted(path.name for path in run.out.iterdir()) == ["checkpoints", "curve.csv", "curve.json"]


def test_trained_policy_takes_only_feasible_actions(tiny_run):
    import micromanip_env  # noqa: F401

    _, run = tiny_run
    act = rllib_policy(run.checkpoint)
    env = gym.make("MicroHand-v0", **TINY_PPO["env_kwargs"])
    for seed in range(3):
        obs, info = env.reset(seed=seed)
        done = False
        while not done:
            action = act(obs, info["action_mask"])
            assert info["action_mask"][action] == 1
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated


def test_train_rllib_is_seeded(tiny_run, ray_cluster, tmp_path):
    config, run = tiny_run
    again = train_rllib(config, seed=0, address=ray_cluster, out=tmp_path / "again", progress=False)
    np.testing.assert_equal([point[:-1] for point in again.curve], [point[:-1] for point in run.curve])  # not the time


def test_infeasible_actions_are_counted_without_the_mask(ray_cluster, tmp_path, monkeypatch):
    """The control of the end-to-end test: with every action shown as feasible, the policy
    takes infeasible ones and the counter sees them (sampling in this process, so the patch
    reaches the environment)."""
    pytest.importorskip("torch")

    masked_observation = MaskedObservation.observation

    def unmasked(self, observation):
        masked = masked_observation(self, observation)
        return {**masked, "action_mask": np.ones_like(masked["action_mask"])}

    monkeypatch.setattr(MaskedObservation, "observation", unmasked)
    config = _write_config(tmp_path, {**TINY_PPO, "num_env_runners": 0, "n_timesteps": 128})
    run = train_rllib(config, seed=0, address=ray_cluster, out=tmp_path / "run", progress=False)
    assert run.curve[-1].infeasible_actions > 0


def test_demos_on_ray_equal_the_single_process_dataset(ray_cluster, tmp_path, monkeypatch):
    """`micromanip demos --ray` records the same episodes as the single-process run."""
    import minari

    from agents.demos import load_demonstrations, record_expert_dataset

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    kwargs = {"object": "b", "max_episode_steps": 16}
    here = record_expert_dataset("micromanip/b/here-v0", n_episodes=6, seed=3, env_kwargs=kwargs, progress=False)
    there = record_expert_dataset("micromanip/b/ray-v0", n_episodes=6, seed=3, env_kwargs=kwargs, progress=False,
                                  ray_address=ray_cluster)
    a, b = load_demonstrations(here), load_demonstrations(there)
    np.testing.assert_array_equal(a.actions, b.actions)
    for key in a.observations:
        np.testing.assert_array_equal(a.observations[key], b.observations[key])
    assert here.storage.metadata["ref_max_score"] == there.storage.metadata["ref_max_score"]
    assert set(minari.list_local_datasets()) >= {"micromanip/b/here-v0", "micromanip/b/ray-v0"}


def test_bench_planners_on_ray_plans_the_same(ray_cluster, tmp_path):
    """`micromanip bench planners --ray` computes the same plans as the single-process run."""
    from agents.cli import main

    common = ["bench", "planners", "--objects", "b", "--amplitudes", "60", "229", "--goals", "2",
              "--baseline-goals", "1", "--baseline-budget", "5", "--no-growth",
              "--starts", "0", "--turns", "--oracle-starts", "0", "--reward-steps", "0"]
    assert main([*common, "--out", str(tmp_path / "here")]) == 0
    assert main([*common, "--out", str(tmp_path / "ray"), "--ray", ray_cluster]) == 0
    here = json.loads((tmp_path / "here" / "planners.json").read_text())["times"]
    there = json.loads((tmp_path / "ray" / "planners.json").read_text())["times"]
    assert [(r["object"], r["amplitude_deg"], r["median_cost"], r["costs_match"]) for r in here] == [
        (r["object"], r["amplitude_deg"], r["median_cost"], r["costs_match"]) for r in there
    ]
