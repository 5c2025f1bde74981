"""Heavy jobs on Ray: joining a cluster and mapping a pure function over work items.

The planner benchmark (objects × goals × seeds) and the expert demonstrations (episodes by
seed) are embarrassingly parallel: each item is a pure function of its arguments. They call
:func:`distributed_map`, which runs that function in this process or, given a Ray address, as
Ray tasks, and returns the same results in the same order either way.

>>> from planner.distributed import distributed_map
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

Token authentication (on by default since Ray 2.61, ``RAY_AUTH_MODE=token``): a local instance
uses the token Ray finds (``RAY_AUTH_TOKEN``, the file ``RAY_AUTH_TOKEN_PATH`` names, or
``~/.ray/auth_token``); when there is none, :func:`connect` gives the instance a random token
that lives only in this process's environment (``RAY_AUTH_TOKEN``, removed again by
:func:`disconnect`), where a bare ``ray.init()`` would write ``~/.ray/auth_token``. Joining a
cluster needs that cluster's token from one of those three sources; none is ever made up.
"""

from __future__ import annotations

import itertools
import logging
import os
import secrets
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
#: Ray's token sources, in the order Ray reads them: the token, a file holding it
#: (then ``~/.ray/auth_token``), and the mode (``token``, Ray's default, or ``disabled``)
TOKEN_ENV_VAR = "RAY_AUTH_TOKEN"
TOKEN_PATH_ENV_VAR = "RAY_AUTH_TOKEN_PATH"
AUTH_MODE_ENV_VAR = "RAY_AUTH_MODE"
#: random bytes of a token made for a local instance (Ray's own tokens: 32 bytes, hex)
SESSION_TOKEN_BYTES = 32

#: the token :func:`connect` put into ``RAY_AUTH_TOKEN`` for a local instance, or ``None``
_session_token: str | None = None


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


def _token_loader() -> Any | None:
    """Ray's token loader when Ray authenticates with tokens in this process, else ``None``."""
    try:
        from ray._raylet import AuthenticationMode, AuthenticationTokenLoader, get_authentication_mode
    except ImportError:  # a Ray release without token authentication
        return None
    if get_authentication_mode() != AuthenticationMode.TOKEN:
        return None
    return AuthenticationTokenLoader.instance()


def _provide_session_token() -> None:
    """Before a local instance starts: in token mode with no token anywhere, put a random one
    into this process's ``RAY_AUTH_TOKEN`` (the instance's processes inherit it), so that Ray
    does not create ``~/.ray/auth_token``."""
    global _session_token
    loader = _token_loader()
    if loader is None or loader.has_token(ignore_auth_mode=True):  # a bad RAY_AUTH_TOKEN_PATH raises here
        return
    _session_token = secrets.token_hex(SESSION_TOKEN_BYTES)
    os.environ[TOKEN_ENV_VAR] = _session_token
    loader.reset_cache()


def _withdraw_session_token() -> None:
    """Remove the token :func:`_provide_session_token` put into the environment, if still there."""
    global _session_token
    if _session_token is None:
        return
    if os.environ.get(TOKEN_ENV_VAR) == _session_token:
        del os.environ[TOKEN_ENV_VAR]
    _session_token = None
    loader = _token_loader()
    if loader is not None:
        loader.reset_cache()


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
    ``address`` says; :func:`disconnect` first to change clusters. Joining a cluster with
    token authentication needs its token here (``RAY_AUTH_TOKEN``, the file
    ``RAY_AUTH_TOKEN_PATH`` names, or ``~/.ray/auth_token``); a cluster started with
    ``RAY_AUTH_MODE=disabled`` needs ``RAY_AUTH_MODE=disabled`` here too. A local instance
    writes no token file: without a token it gets one for this process only (see the module).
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
            _provide_session_token()
            try:
                ray.init(address=LOCAL, num_cpus=num_cpus or available_cpus(), include_dashboard=False, **options)
            except BaseException:
                _withdraw_session_token()
                raise
        else:
            try:
                ray.init(address=address, **options)
            except (ConnectionError, ray.exceptions.AuthenticationError) as exc:
                reason = str(exc).rstrip(". ")
                raise ConnectionError(
                    f"cannot join the Ray cluster at {address!r}: {reason}. Check that `ray start --head` "
                    "runs there and this machine can reach it. A cluster with token authentication (Ray's "
                    f"default) needs its token here: {TOKEN_ENV_VAR}, the file {TOKEN_PATH_ENV_VAR} names, "
                    f"or ~/.ray/auth_token (`ray get-auth-token` on the head prints it); a cluster started "
                    f"with {AUTH_MODE_ENV_VAR}=disabled needs {AUTH_MODE_ENV_VAR}=disabled here."
                ) from None
    return str(ray.get_runtime_context().gcs_address)


def disconnect() -> None:
    """Leave the Ray cluster (a local instance started by :func:`connect` stops, and the token
    it was given for this process goes with it)."""
    ray = require_ray()
    if ray.is_initialized():
        ray.shutdown()
    _withdraw_session_token()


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
