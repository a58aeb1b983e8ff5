"""Where a sweep runs: a Dask scheduler's and a dashboard's address, checked before use.

``check_scheduler(text)`` and ``check_dashboard(text)`` refuse a malformed address in one
ConfigError (the forms expected); ``probe_scheduler(address, timeout_s)`` opens a connection
and asks for the service's identity within timeout_s in all (TCP connect and Dask's
handshake): a service that is not a Dask scheduler (an HTTP server answering 400, a port that
accepts and stays silent) is one ConfigError, not a traceback or a wait for ever.
"""

from __future__ import annotations

import asyncio
import ipaddress
import math
import re

from irtrack.records.errors import ConfigError

CONNECT_TIMEOUT_S = 20.0
MAX_CONNECT_TIMEOUT_S = 3600.0
SCHEMES = ("tcp", "tls")
_HOSTNAME = re.compile(r"(?=.{1,253}$)[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?"
                       r"(\.[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?)*")


def _host_ok(host: str) -> bool:
    """An IPv4 / IPv6 address ([...] stripped) or a host name (RFC 1123 labels, not all
    digits: 999.1.1.1 is a bad IPv4 address, not a name)."""
    try:
        ipaddress.ip_address(host.strip("[]") if host.startswith("[") else host)
        return True
    except ValueError:
        return (bool(_HOSTNAME.fullmatch(host))
                and not re.fullmatch(r"[0-9.]+", host))


def _host_port(text: str) -> tuple[str, str]:
    host, sep, port = text.rpartition(":")
    if not sep:
        return text, ""
    return host, port


def check_scheduler(text: str) -> str:
    """A scheduler address, 'tcp://HOST:PORT' (or tls://, or HOST:PORT for tcp); ConfigError
    names the forms expected."""
    forms = ("expected tcp://HOST:PORT (or tls://HOST:PORT) of a running `dask scheduler`,"
             " e.g. tcp://10.0.0.5:8786")
    scheme, sep, rest = text.partition("://")
    if not sep:
        scheme, rest = "tcp", text
    host, port = _host_port(rest)
    if (scheme not in SCHEMES or not _host_ok(host) or not port.isdigit()
            or not 1 <= int(port) <= 65535):
        raise ConfigError(f"--scheduler {text!r}: {forms}")
    return f"{scheme}://{host}:{int(port)}"


def check_dashboard(text: str) -> str:
    """A dashboard address, 'HOST:PORT' or ':PORT' (0: any free port); ConfigError names the
    form expected."""
    host, port = _host_port(text)
    if (not port.isdigit() or not 0 <= int(port) <= 65535
            or (host and not _host_ok(host))):
        raise ConfigError(f"--dashboard {text!r}: expected HOST:PORT with a port 0..65535"
                          " (0: any free one), e.g. 127.0.0.1:8787 or :8787")
    return text


def check_timeout(value: float) -> float:
    """--connect-timeout S: finite, > 0 and <= MAX_CONNECT_TIMEOUT_S."""
    if not (math.isfinite(value) and 0 < value <= MAX_CONNECT_TIMEOUT_S):
        raise ConfigError(f"--connect-timeout {value:g}: expected seconds > 0 and <="
                          f" {MAX_CONNECT_TIMEOUT_S:g} (default {CONNECT_TIMEOUT_S:g})")
    return float(value)


def probe_scheduler(address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """Connect to ``address`` and ask for its identity, all within timeout_s; ConfigError,
    one line, unless a Dask scheduler answers."""
    fix = "start `dask scheduler` and `dask worker` there, or drop --scheduler"
    try:
        try:
            kind = asyncio.run(asyncio.wait_for(_identity(address, timeout_s), timeout_s))
        except OSError as exc:  # Dask's own timeout (of the connect or its handshake)
            if "timed out" in str(exc).lower():
                raise TimeoutError from None
            raise
    except TimeoutError:
        raise ConfigError(f"the Dask scheduler {address} did not answer within {timeout_s:g} s"
                          " (nothing listens there, or a service that is not Dask;"
                          f" --connect-timeout sets the wait); {fix}") from None
    except OSError as exc:
        raise ConfigError(f"cannot reach the Dask scheduler {address} ("
                          f"{' '.join(str(exc).split())[:160]}); {fix}") from None
    except Exception as exc:  # a service that speaks another protocol: any decoding error
        raise ConfigError(f"{address} is not a Dask scheduler (its answer is not Dask's"
                          f" protocol: {type(exc).__name__}); {fix}") from None
    if kind != "Scheduler":
        raise ConfigError(f"{address} is a Dask {kind or 'service'}, not a scheduler; give the"
                          " scheduler's address (`dask scheduler` prints it)")


async def _identity(address: str, timeout_s: float) -> str | None:
    from distributed.comm import connect

    comm = await connect(address, timeout=timeout_s)
    try:
        await comm.write({"op": "identity", "reply": True})
        reply = await comm.read()
    finally:
        comm.abort()
    return reply.get("type") if isinstance(reply, dict) else None
