"""Addresses checked before anything is opened (Zenoh key prefixes and locators, hosts of MAVLink
URLs): one that can never work is a bad config (exit 2, one line), not a warning repeated forever."""

from __future__ import annotations

import ipaddress
import re

_LABEL = re.compile(r"^(?!-)[A-Za-z0-9-]{1,63}(?<!-)$")
IP_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws")
OTHER_PROTOCOLS = ("unixsock-stream", "unixpipe", "serial", "vsock")


def key_prefix_error(prefix: object) -> str | None:
    """Why prefix is not a plain Zenoh key (chunks of non-wildcard characters joined by '/')."""
    if not isinstance(prefix, str) or not prefix:
        return "must be a non-empty string"
    chunks = prefix.split("/")
    if any(not c for c in chunks):
        return "must not begin or end with '/' nor hold '//'"
    if any(ch in prefix for ch in "*$?#") or any(ch.isspace() for ch in prefix):
        return "must be a plain key: no wildcards (* $ ? #) and no spaces"
    return None


def is_ip_address(host: str) -> bool:
    """An IPv4 or IPv6 address (the latter possibly in brackets)."""
    h = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    try:
        ipaddress.ip_address(h)
    except ValueError:
        return False
    return True


def host_error(host: str) -> str | None:
    """Why host is neither an IP address nor a host name (RFC 1123)."""
    if is_ip_address(host):
        return None
    labels = host.split(".")
    if all(p.isdigit() for p in labels) or not all(_LABEL.match(p) for p in labels):
        return f"{host!r} is not an IP address or host name"
    return None


def locator_error(locator: object) -> str | None:
    """Why locator is not a Zenoh locator like 'tcp/127.0.0.1:7447' that could work."""
    if not isinstance(locator, str) or "/" not in locator:
        return "is not a locator like 'tcp/127.0.0.1:7447'"
    proto, address = locator.split("/", 1)
    address = address.split("?", 1)[0].split("#", 1)[0]
    if proto in OTHER_PROTOCOLS:
        return None if address else "has no address"
    if proto not in IP_PROTOCOLS:
        return f"protocol {proto!r} is not one of {', '.join(IP_PROTOCOLS + OTHER_PROTOCOLS)}"
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        return "needs host:port with a port in 1..65535"
    return host_error(host)
