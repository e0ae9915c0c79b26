"""The items of a check_many — (vertices, contacts[, eps[, pose]]) — and their errors, named by
index; shared by BreakageModel and CheckPool so both answer a batch the same way."""
from __future__ import annotations

import logging

log = logging.getLogger("granbreak")
ON_ERROR = ("raise", "skip")


def check_on_error(on_error: str) -> None:
    if on_error not in ON_ERROR:
        raise ValueError(f"on_error must be one of {ON_ERROR}, got {on_error!r}.")


def as_item(item, k: int):
    """The item itself when it has 2 to 4 parts, else a TypeError."""
    try:
        n = len(item)
    except TypeError:
        n = -1
    if not 2 <= n <= 4:
        raise TypeError(f"an item must be (vertices, contacts[, eps[, pose]]), got {type(item).__name__}.")
    return item


def raise_interrupt(err: BaseException) -> None:
    """Raise the Ctrl-C or SIGTERM (a KeyboardInterrupt) that err carries as its cause or context,
    if any. A signal handler that raises while a compiled (numba) function's dispatcher runs Python
    code comes out as SystemError("... returned a result with an exception set") with the interrupt
    as its __cause__: an `except Exception` around a check would count it as a failed check and go on
    (a SIGTERM to a crushing run, which then ran on)."""
    seen = set()
    e = err
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            raise e
        seen.add(id(e))
        e = e.__cause__ or e.__context__


def with_index(e: Exception, k: int) -> Exception:
    """The error e with its message starting "item k: " (same type when it can be rebuilt from a message)."""
    msg = f"item {k}: {e}"
    try:
        err = type(e)(msg)
    except Exception:                                  # noqa: BLE001 — an exception that needs other arguments
        err = RuntimeError(f"{type(e).__name__}: {msg}")
    return err


def check_each(check, items, on_error: str):
    """(verdicts, errors) of check(*item) for each item, in order: on_error "raise" raises the first
    failing item's error ("item k: ..."); "skip" gives None for it, keeps (k, error) in errors and
    logs it (logger "granbreak")."""
    check_on_error(on_error)
    out, errors = [], []
    for k, item in enumerate(items):
        try:
            out.append(check(*as_item(item, k)))
        except Exception as e:                       # noqa: BLE001 — named, then raised or kept
            raise_interrupt(e)
            err = with_index(e, k)
            if on_error == "raise":
                raise err from e
            errors.append((k, err))
            log.warning("breakage check skipped: %s: %s", type(err).__name__, err)
            out.append(None)
    return out, errors
