"""Bus URLs: the one place that turns a string into a python-can bus.

Accepted forms::

    socketcan:vcan0                              Linux SocketCAN (real can0 or virtual vcan0)
    virtual:NAME                                 python-can in-process virtual bus (tests only)
    zenoh:CHANNEL                                the `zenoh` interface (docs/zenoh.md), zero-config
                                                 loopback rendezvous on tcp/127.0.0.1:7447
    zenoh:CHANNEL?connect=tcp/127.0.0.1:7447&listen=tcp/127.0.0.1:7448&mode=peer|router|client
    zenoh:CHANNEL?...&tag=DRV1_CTRL&accept_from=PLANT
                                                 source tags: publish under a tag / receive only from
                                                 buses with those tags (docs/zenoh.md)
    <python-can interface>:<channel>[@bitrate]   anything else python-can supports, e.g.
                                                 pcan:PCAN_USBBUS1@500000, slcan:/dev/ttyACM0@500000,
                                                 kvaser:0@500k

Every form takes optional `?key=value&...` options, passed to the python-can bus constructor as keyword
arguments ("true"/"false" become booleans, integers become ints; for zenoh, `connect`, `listen` and `accept_from` may
be repeated or comma-separated). `@bitrate` accepts a plain number or a k/M suffix (500k, 1M).

python-can's `udp_multicast` interface is refused: it sends to a multicast group on the real network,
and the bench is loopback-only; use `zenoh:` to join processes instead.
"""
from __future__ import annotations

import errno
import re
from dataclasses import dataclass, field
from typing import Any
from urllib.parse import parse_qsl

ACCEPTED = (
    "accepted bus URLs: 'socketcan:vcan0', 'virtual:NAME', "
    "'zenoh:CHANNEL[?connect=tcp/127.0.0.1:7447&listen=tcp/127.0.0.1:7448&mode=peer|router|client]', "
    "or '<python-can interface>:<channel>[@bitrate]' (e.g. 'pcan:PCAN_USBBUS1@500000', "
    "'slcan:/dev/ttyACM0@500000')"
)

#: interfaces refused on purpose, with the reason
REFUSED = {
    "udp_multicast": (
        "python-can's 'udp_multicast' interface is not allowed: it sends to a multicast group on "
        "non-loopback addresses; use 'zenoh:CHANNEL' to connect processes on this machine"
    ),
}

ZENOH_MODES = ("peer", "router", "client")
_ZENOH_KEYS = {"connect", "listen", "mode"}
_CHANNEL_RE = re.compile(r"^[A-Za-z0-9_.\-]+(/[A-Za-z0-9_.\-]+)*$")
_BITRATE_RE = re.compile(r"^(\d+(?:\.\d+)?)([kKmM]?)$")


class BusURLError(ValueError):
    """A bus URL that cannot be parsed or names an interface that cannot be used."""


class BusOpenError(OSError):
    """Opening a bus failed for an environmental reason (kept as OSError with the original errno)."""

    def __str__(self) -> str:
        return self.strerror or super().__str__()       # the message alone, without "[Errno N]"


@dataclass(slots=True)
class BusSpec:
    """A parsed bus URL. `kwargs()` gives the keyword arguments for `can.Bus`."""

    url: str
    interface: str
    channel: str
    bitrate: int | None = None
    options: dict[str, Any] = field(default_factory=dict)

    def kwargs(self) -> dict[str, Any]:
        kw: dict[str, Any] = {"interface": self.interface, "channel": self.channel}
        if self.bitrate is not None:
            kw["bitrate"] = self.bitrate
        kw.update(self.options)
        return kw

    def __str__(self) -> str:
        return self.url


def _known_interfaces() -> list[str]:
    import can.interfaces

    return sorted(set(can.interfaces.VALID_INTERFACES) - set(REFUSED))


def _parse_bitrate(text: str, url: str) -> int:
    m = _BITRATE_RE.match(text.strip())
    if not m:
        raise BusURLError(f"bad bitrate {text!r} in bus URL {url!r}: use a number like 500000 or 500k")
    value = float(m.group(1)) * {"": 1, "k": 1e3, "m": 1e6}[m.group(2).lower()]
    if value <= 0 or value != int(value):
        raise BusURLError(f"bad bitrate {text!r} in bus URL {url!r}")
    return int(value)


def _coerce(value: str) -> Any:
    low = value.lower()
    if low in ("true", "yes", "on"):
        return True
    if low in ("false", "no", "off"):
        return False
    if re.fullmatch(r"[+-]?\d+", value):
        return int(value)
    if re.fullmatch(r"0[xX][0-9a-fA-F]+", value):
        return int(value, 16)
    return value


def parse_bus_url(url: str) -> BusSpec:
    """Parse a bus URL (see the module docstring). Raises BusURLError naming the accepted forms."""
    try:
        return _parse(url)
    except BusURLError as exc:
        text = str(exc)
        if ACCEPTED not in text:
            raise BusURLError(f"{text}; {ACCEPTED}") from None
        raise


def _parse(url: str) -> BusSpec:
    if not isinstance(url, str) or not url.strip():
        raise BusURLError(f"empty bus URL; {ACCEPTED}")
    text = url.strip()
    if ":" not in text:
        raise BusURLError(f"bus URL {url!r} has no '<interface>:' prefix; {ACCEPTED}")
    interface, rest = text.split(":", 1)
    interface = interface.strip().lower()
    if rest.startswith("//"):  # tolerate socketcan://vcan0
        rest = rest[2:]
    if not interface:
        raise BusURLError(f"bus URL {url!r} has an empty interface name; {ACCEPTED}")
    if interface in REFUSED:
        raise BusURLError(f"{REFUSED[interface]} (URL {url!r}); {ACCEPTED}")

    query = ""
    if "?" in rest:
        rest, query = rest.split("?", 1)
    pairs = parse_qsl(query, keep_blank_values=True, strict_parsing=False) if query else []
    if query and not pairs:
        raise BusURLError(f"bad options {query!r} in bus URL {url!r}: use ?key=value&key=value")
    for k, v in pairs:
        if not k:
            raise BusURLError(f"bad option {k}={v!r} in bus URL {url!r}")

    bitrate = None
    if "@" in rest:
        chan, _, br = rest.rpartition("@")
        bitrate = _parse_bitrate(br, url)
        rest = chan
    channel = rest.strip()
    if not channel:
        raise BusURLError(f"bus URL {url!r} has no channel after '{interface}:'; {ACCEPTED}")

    if interface == "zenoh":
        return _parse_zenoh(url, channel, bitrate, pairs)

    known = _known_interfaces()
    if interface not in known:
        raise BusURLError(
            f"unknown CAN interface {interface!r} in bus URL {url!r}; python-can knows: "
            f"{', '.join(known)}; {ACCEPTED}"
        )
    options: dict[str, Any] = {}
    for k, v in pairs:
        if k in ("interface", "channel"):
            raise BusURLError(f"option {k!r} in bus URL {url!r} conflicts with the URL itself")
        if k == "bitrate":
            if bitrate is not None:
                raise BusURLError(f"bitrate given twice in bus URL {url!r}")
            bitrate = _parse_bitrate(v, url)
            continue
        options[k] = _coerce(v)
    return BusSpec(url=url, interface=interface, channel=channel, bitrate=bitrate, options=options)


# the options of a zenoh: URL: rt.bus.zenoh.bus.ZenohBus's keyword arguments (tests/unit/rt/test_busurl.py
# checks the two agree), so that a typo (`accept_frm=`) is refused instead of silently doing nothing
ZENOH_OPTIONS = ("connect", "listen", "local", "local_timeout", "mode", "rx_queue_size", "rx_mode", "timestamp", "express", "key_prefix",
                 "fd", "tag", "accept_from", "stream", "lane", "tls_root_ca", "tls_cert", "tls_key", "tls_mtls",
                 "auth_user", "auth_password_file", "auth_dictionary_file", "receive_own_messages")


SECURE_PROTOCOLS = ("tls", "quic")           # authenticated transports: may reach other machines


def is_loopback(endpoint: str) -> bool:
    """tcp/127.0.0.1:7447, tcp/[::1]:7447, tcp/localhost:7447: an endpoint on this machine only."""
    import ipaddress
    addr = endpoint.partition("/")[2].split("#", 1)[0]
    host = addr[1:addr.find("]")] if addr.startswith("[") else addr.rsplit(":", 1)[0]
    try:
        return host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _check_reach(url: str, eps: list[str], allow_remote: bool) -> None:
    """Only loopback endpoints, but for TLS/QUIC ones or with allow_remote=1 (refused before Zenoh opens)."""
    for ep in eps:
        if not is_loopback(ep) and ep.split("/", 1)[0] not in SECURE_PROTOCOLS and not allow_remote:
            raise BusURLError(f"zenoh endpoint {ep!r} in {url!r} is not on loopback: the bench stays on this "
                              f"machine unless you say so - use tls/ (docs/security.md) or add allow_remote=1")


def _parse_zenoh(url: str, channel: str, bitrate: int | None, pairs: list[tuple[str, str]]) -> BusSpec:
    if bitrate is not None:
        raise BusURLError(f"zenoh buses have no bitrate: drop the '@...' from {url!r}")
    if not _CHANNEL_RE.match(channel):
        raise BusURLError(
            f"bad zenoh channel {channel!r} in {url!r}: use letters, digits, '_', '-', '.' "
            f"(optionally '/'-separated); {ACCEPTED}"
        )
    options: dict[str, Any] = {}
    allow_remote = False
    for k, v in pairs:
        if k == "allow_remote":
            if v not in ("0", "1", "true", "false"):
                raise BusURLError(f"allow_remote={v!r} in {url!r}: give 1 or 0")
            allow_remote = v in ("1", "true")
        elif k in ("connect", "listen"):
            eps = [e.strip() for e in v.split(",") if e.strip()]
            if not eps:
                raise BusURLError(f"empty {k}= in {url!r}; e.g. {k}=tcp/127.0.0.1:7447")
            for ep in eps:
                if not re.match(r"^[a-z0-9]+/.+", ep):
                    raise BusURLError(
                        f"bad zenoh endpoint {ep!r} in {url!r}: expected <proto>/<address>, "
                        f"e.g. tcp/127.0.0.1:7447"
                    )
            options.setdefault(k, []).extend(eps)
        elif k == "accept_from":
            tags = [t.strip() for t in v.split(",") if t.strip()]
            if not tags:
                raise BusURLError(f"empty accept_from= in {url!r}; e.g. accept_from=PLANT")
            options.setdefault(k, []).extend(tags)
        elif k == "mode":
            if v not in ZENOH_MODES:
                raise BusURLError(f"bad zenoh mode {v!r} in {url!r}: use one of {', '.join(ZENOH_MODES)}")
            options["mode"] = v
        elif k in ("interface", "channel"):
            raise BusURLError(f"option {k!r} in bus URL {url!r} conflicts with the URL itself")
        elif k not in ZENOH_OPTIONS:
            from rt.base.check import unknown
            raise BusURLError(f"{unknown('zenoh option', k, ZENOH_OPTIONS)} in {url!r}")
        else:
            options[k] = _coerce(v)
    _check_reach(url, [*options.get("connect", []), *options.get("listen", [])], allow_remote)
    return BusSpec(url=url, interface="zenoh", channel=channel, bitrate=None, options=options)


def _bigger_send_buffer(bus, size: int = 1 << 20) -> None:
    """A SocketCAN socket's send buffer, raised so that a lockstep burst fits while the kernel (slow in an
    emulated VM) has not delivered the previous one yet; kept as it is where that is not permitted."""
    import socket
    sock = getattr(bus, "socket", None)
    for opt in (getattr(socket, "SO_SNDBUFFORCE", None), socket.SO_SNDBUF):
        if sock is None or opt is None:
            continue
        try:
            sock.setsockopt(socket.SOL_SOCKET, opt, size)
            return
        except OSError:
            continue


def open_bus(url_or_spec: "str | BusSpec", **kw: Any):
    """Open a python-can bus from a URL or BusSpec; `kw` adds/overrides constructor arguments.

    Environmental failures get clear messages: a kernel without AF_CAN (errno 97) raises BusOpenError
    pointing at tools/vcan-vm; a missing SocketCAN interface raises BusOpenError saying how to make it.
    """
    import can

    spec = parse_bus_url(url_or_spec) if isinstance(url_or_spec, str) else url_or_spec
    if spec.interface in REFUSED:
        raise BusURLError(REFUSED[spec.interface])
    args = spec.kwargs()
    args.update(kw)
    try:
        bus = can.Bus(**args)
        if spec.interface == "socketcan":
            _bigger_send_buffer(bus)
        return bus
    except OSError as exc:
        if exc.errno == errno.EAFNOSUPPORT and spec.interface == "socketcan":
            raise BusOpenError(
                exc.errno,
                f"cannot open {spec.url!r}: this kernel has no AF_CAN socket support (SocketCAN), "
                f"errno {exc.errno} ({exc.strerror}). Run SocketCAN work inside the VM from "
                f"tools/vcan-vm, or use 'zenoh:CHANNEL' / 'virtual:NAME' buses instead",
            ) from exc
        if exc.errno in (errno.ENODEV, errno.ENXIO) and spec.interface == "socketcan":
            raise BusOpenError(
                exc.errno,
                f"cannot open {spec.url!r}: no network interface {spec.channel!r} "
                f"({exc.strerror}); create a virtual one with 'sudo ip link add dev {spec.channel} "
                f"type vcan && sudo ip link set up {spec.channel}' (or use tools/vcan-vm)",
            ) from exc
        raise
    except (BusURLError, BusOpenError):
        raise
    except ValueError as exc:           # a bad option value the interface refused
        raise BusURLError(f"cannot open {spec.url!r}: {exc}") from exc
    except NotImplementedError as exc:  # python-can: unknown interface (e.g. a BusSpec built by hand)
        raise BusURLError(f"{exc}; python-can knows: {', '.join(_known_interfaces())}") from exc
    except Exception as exc:            # noqa: BLE001 - the transport's own error (zenoh: cannot bind/connect)
        if not isinstance(exc, can.CanError) and spec.interface != "zenoh":
            raise
        # one line, without the Rust source locations zenoh appends
        why = re.sub(r"\s+at \S+\.rs:\d+\.?", "", (str(exc).splitlines() or [type(exc).__name__])[0])
        raise BusOpenError(0, f"cannot open bus {spec.url!r}: {why}") from exc
