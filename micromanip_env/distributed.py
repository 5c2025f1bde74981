"""Heavy jobs on Ray: joining a cluster and mapping a pure function over work items.

The planner benchmark (objects × goals × seeds) and the expert demonstrations (episodes by
seed) are embarrassingly parallel: each item is a pure function of its arguments. They call
:func:`distributed_map`, which runs that function in this process or, given a Ray address, as
Ray tasks, and returns the same results in the same order either way.

>>> from micromanip_env.distributed import distributed_map
>>> distributed_map(pow, [(2, 3), (3, 2)], star=True, progress=False)
[8, 9]

``ray_address`` is ``None`` (this process, no Ray needed), ``"local"`` (a Ray instance started
for this process on this machine), ``"auto"`` (the cluster named by ``RAY_ADDRESS`` or the one
``ray start`` runs on this machine) or ``"HOST:PORT"`` of a cluster's head node. Ray is an
optional extra (``pip install 'microhand[ray]'``) and is imported only when it is asked for.

On a cluster every node must have ``microhand`` installed (the same version): the mapped
function is sent by reference to its module. ``MICROMANIP_CACHE``, when set in the driver, is
passed on to the workers, so tables land in the same folder on every node; each node computes
its tables once and then reads them from its disk cache.
"""

from __future__ import annotations

import itertools
import logging
import os
import sys
from collections.abc import Callable, Iterable, Sequence
from types import ModuleType
from typing import Any, TypeVar

__all__ = [
    "LOCAL",
    "RAY_INSTALL_HINT",
    "add_ray_option",
    "available_cpus",
    "connect",
    "disconnect",
    "distributed_map",
    "ray_map",
    "require_ray",
]

T = TypeVar("T")
R = TypeVar("R")

#: the address that starts a Ray instance for this process on this machine
LOCAL = "local"
#: how to install what this module needs
RAY_INSTALL_HINT = "pip install 'microhand[ray]'"
#: with this set to 0 before Ray is imported, Ray binds a local instance to loopback only
LOOPBACK_ENV_VAR = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
#: driver environment variables handed to every Ray worker when set
FORWARDED_ENV_VARS = ("MICROMANIP_CACHE",)


def require_ray() -> ModuleType:
    """The ``ray`` module, or ``ModuleNotFoundError`` saying how to install the extra."""
    try:
        import ray
    except ModuleNotFoundError as exc:
        if exc.name != "ray":
            raise
        raise ModuleNotFoundError(
            f"Ray is not installed; distributed runs need the 'ray' extra: {RAY_INSTALL_HINT}", name="ray"
        ) from None
    return ray


def available_cpus() -> int:
    """CPUs this process may run on (its affinity mask, not the machine's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


_available_cpus = available_cpus


def _runtime_env() -> dict[str, Any]:
    env_vars = {name: os.environ[name] for name in FORWARDED_ENV_VARS if os.environ.get(name)}
    return {"env_vars": env_vars} if env_vars else {}


def connect(address: str | None = None, *, num_cpus: int | None = None) -> str:
    """Join a Ray cluster, or start a local Ray instance; return the cluster's address.

    :param address: ``None`` or ``"local"``: start a Ray instance for this process on this
        machine (no dashboard, bound to ``num_cpus``, stopped when the process ends); ``"auto"``: the cluster in
        ``RAY_ADDRESS`` or the one ``ray start`` runs on this machine; ``"HOST:PORT"``: the
        cluster whose head node listens there (``ray start --head`` prints it).
    :param num_cpus: CPUs of a local instance (default: the CPUs this process may use);
        ignored when joining a cluster, whose nodes declare their own.
    :returns: the ``HOST:PORT`` address of the cluster's head node.

    When Ray is already initialised in this process it is reused as it is, whatever
    ``address`` says; :func:`disconnect` first to change clusters. A cluster with token
    authentication needs ``RAY_AUTH_MODE=token`` and its token (``RAY_AUTH_TOKEN`` or
    ``~/.ray/auth_token``) in the driver's environment.
    """
    if num_cpus is not None and num_cpus < 1:
        raise ValueError(f"num_cpus must be ≥ 1, got {num_cpus}")
    if (address is None or address == LOCAL) and "ray" not in sys.modules:
        # a single-machine instance stays on loopback (127.0.0.1), not the routable address
        os.environ.setdefault(LOOPBACK_ENV_VAR, "0")
    ray = require_ray()
    if not ray.is_initialized():
        options: dict[str, Any] = {"runtime_env": _runtime_env(), "logging_level": logging.WARNING}
        if address is None or address == LOCAL:
            ray.init(address=LOCAL, num_cpus=num_cpus or available_cpus(), include_dashboard=False, **options)
        else:
            try:
                ray.init(address=address, **options)
            except (ConnectionError, ray.exceptions.AuthenticationError) as exc:
                raise ConnectionError(
                    f"cannot join the Ray cluster at {address!r}: {exc}. Check that `ray start --head` "
                    "runs there and this machine can reach it; a cluster with token authentication "
                    "also needs RAY_AUTH_MODE=token and its token (RAY_AUTH_TOKEN or ~/.ray/auth_token) here."
                ) from None
    return str(ray.get_runtime_context().gcs_address)


def disconnect() -> None:
    """Leave the Ray cluster (a local instance started by :func:`connect` stops)."""
    ray = require_ray()
    if ray.is_initialized():
        ray.shutdown()


def _chunks(items: Sequence[T], size: int) -> list[Sequence[T]]:
    return [items[start:start + size] for start in range(0, len(items), size)]


def _apply(fn: Callable[..., R], chunk: Sequence[Any], star: bool) -> list[R]:
    """The results of ``fn`` over one chunk of items (the body of every Ray task)."""
    if star:
        return [fn(*item) for item in chunk]
    return [fn(item) for item in chunk]


def ray_map(
    fn: Callable[..., R],
    items: Iterable[Any],
    address: str | None = None,
    progress: bool = True,
    *,
    star: bool = False,
    chunksize: int = 1,
    num_cpus: float = 1.0,
    desc: str | None = None,
) -> list[R]:
    """``[fn(item) for item in items]``, computed as Ray tasks, results in input order.

    :param fn: a pure function of one item (of the item's fields with ``star``), defined at
        module level in an installed package so every worker can import it. It is sent to
        the cluster once, however many items there are.
    :param items: the work items (materialised into a list first), each picklable.
    :param address: the cluster, as in :func:`connect` (default: a local Ray instance).
    :param progress: show a ``tqdm`` bar of finished items (on stderr).
    :param star: call ``fn(*item)`` (like :func:`itertools.starmap`) instead of ``fn(item)``.
    :param chunksize: items per task (≥ 1); raise it when one item takes milliseconds, so the
        task overhead (about a millisecond) does not dominate.
    :param num_cpus: CPUs Ray reserves for each task (> 0).
    :param desc: label of the progress bar.
    :returns: the results, ``results[i]`` from ``items[i]``, equal to the single-process map
        for a pure ``fn`` whatever the scheduling.

    The first task that raises cancels the others and re-raises its exception (a
    ``RayTaskError`` that is also an instance of the original exception's class).
    """
    if isinstance(chunksize, bool) or not isinstance(chunksize, int) or chunksize < 1:
        raise ValueError(f"chunksize must be an integer ≥ 1, got {chunksize!r}")
    if not num_cpus > 0:
        raise ValueError(f"num_cpus must be > 0, got {num_cpus}")
    items = list(items)
    if not items:
        return []
    ray = require_ray()
    from tqdm.auto import tqdm

    connect(address)
    task = ray.remote(num_cpus=num_cpus)(_apply)
    fn_ref = ray.put(fn)
    chunks = _chunks(items, chunksize)
    refs = [task.remote(fn_ref, chunk, star) for chunk in chunks]
    sizes = {ref: len(chunk) for ref, chunk in zip(refs, chunks, strict=True)}
    results: dict[Any, list[R]] = {}
    pending = list(refs)
    with tqdm(total=len(items), desc=desc, unit="item", disable=not progress) as bar:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            try:
                values = ray.get(done)
            except BaseException:
                for ref in pending:
                    ray.cancel(ref)
                raise
            results.update(zip(done, values, strict=True))
            bar.update(sum(sizes[ref] for ref in done))
    return list(itertools.chain.from_iterable(results[ref] for ref in refs))


_RAY_HELP = (
    "run the work items as Ray tasks: nothing or 'local' (a Ray instance on this machine), "
    "'auto' (RAY_ADDRESS or the cluster on this machine) or HOST:PORT of a head node "
    "(needs the 'ray' extra); same results as without it"
)


def add_ray_option(parser: Any, help: str = _RAY_HELP) -> None:
    """Add ``--ray [ADDRESS]`` to an argparse parser (``--ray`` alone means ``"local"``)."""
    parser.add_argument("--ray", nargs="?", const=LOCAL, default=None, metavar="ADDRESS", help=help)


def distributed_map(
    fn: Callable[..., R],
    items: Iterable[Any],
    ray_address: str | None = None,
    progress: bool = True,
    *,
    star: bool = False,
    chunksize: int = 1,
    desc: str | None = None,
) -> list[R]:
    """``[fn(item) for item in items]`` in this process, or on Ray when given an address.

    :param ray_address: ``None``: run here, one item after the other (Ray not needed);
        otherwise the cluster, as in :func:`connect` (``"local"``, ``"auto"``, ``"HOST:PORT"``).
    :returns: the same list either way, for a pure ``fn``.

    The other parameters are those of :func:`ray_map` (``chunksize`` only matters on Ray).
    This is what a command's ``--ray [ADDRESS]`` option feeds.
    """
    if ray_address is not None:
        return ray_map(fn, items, ray_address, progress, star=star, chunksize=chunksize, desc=desc)
    from tqdm.auto import tqdm

    items = list(items)
    return _apply(fn, tqdm(items, desc=desc, unit="item", disable=not progress), star)
