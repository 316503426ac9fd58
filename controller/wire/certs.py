"""Certificates of the secure bus: one certificate authority, one certificate per role.

``flexteleop certs DIR`` writes, in ``DIR``:

- ``ca.pem`` (the authority every process trusts) and ``ca.key`` (its key: needed only to issue
  certificates again; keep it off the machines that run the robot once the roles are issued);
- for each role of :data:`ROLES`, ``<role>.pem`` and ``<role>.key``.

Every certificate's subject common name is its role: that name is what Zenoh's access control
matches (``cert_common_names``, :mod:`controller.wire.secure`), so the certificate a process
presents decides what it may read and write. Keys are EC P-256; a certificate names
``localhost``, ``127.0.0.1`` and ``::1`` and every ``--host`` (the names or addresses a remote
process dials), and may both serve and connect (extended key usage serverAuth + clientAuth).
Private keys are written owner-only (0600). The roles:

- ``controller``: the hub of the bus; the only one whose setpoints reach the rig;
- ``rig``: the (simulated or real) rig: sends measurements, receives setpoints;
- ``console``: an operator: commands, hands, the lease, resets, parameter sets;
- ``tool``: the command-line tools that watch (``status``, ``record``) and the e-stop.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
from collections.abc import Sequence
from pathlib import Path

from rigsim.errors import ConfigError

ROLES = ("controller", "rig", "console", "tool")
CA_NAME = "flexteleop bus CA"
DEFAULT_DAYS = 365
LOCAL_NAMES = ("localhost", "127.0.0.1", "::1")


class CertificateError(ConfigError):
    """A certificate directory that cannot serve the secure bus: names the file and why."""


def cert_paths(directory: str | os.PathLike[str], role: str) -> tuple[Path, Path, Path]:
    """(CA certificate, the role's certificate, its key) in ``directory``; raises
    :class:`CertificateError` naming the first missing file (and how to make them)."""
    if role not in ROLES:
        raise CertificateError("role", f"must be one of {ROLES}, got {role!r}")
    d = Path(directory)
    paths = (d / "ca.pem", d / f"{role}.pem", d / f"{role}.key")
    for p in paths:
        if not p.is_file():
            raise CertificateError(str(p), f"missing: make the certificates with 'flexteleop certs {d}'")
    return paths


def _name(common_name: str):
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _alt_names(hosts: Sequence[str]):
    from cryptography import x509

    names: list[x509.GeneralName] = []
    for h in dict.fromkeys([*LOCAL_NAMES, *hosts]):  # ordered, without repeats
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            names.append(x509.DNSName(h))
    return x509.SubjectAlternativeName(names)


def _write_key(path: Path, key) -> None:
    from cryptography.hazmat.primitives import serialization

    data = key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.chmod(path, 0o600)  # an existing file keeps its mode through O_CREAT


def _write_cert(path: Path, cert) -> None:
    from cryptography.hazmat.primitives import serialization

    path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))


def make_certs(
    directory: str | os.PathLike[str],
    hosts: Sequence[str] = (),
    days: int = DEFAULT_DAYS,
    force: bool = False,
) -> list[Path]:
    """Write the authority and one certificate per role into ``directory`` (module doc); returns
    the files written. A directory that already holds certificates is refused unless ``force``
    (issuing anew replaces every process's trust)."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID

    if isinstance(days, bool) or not isinstance(days, int) or not 1 <= days <= 3650:
        raise CertificateError("days", f"must be a whole number of days in [1, 3650], got {days!r}")
    for h in hosts:
        if not h or any(c.isspace() for c in h) or "/" in h:
            raise CertificateError("host", f"must be a host name or an IP address, got {h!r}")
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    existing = [p.name for p in sorted(d.glob("*.pem"))]
    if existing and not force:
        raise CertificateError(str(d), f"already holds {', '.join(existing)}: pass --force to issue anew")
    now = dt.datetime.now(dt.UTC) - dt.timedelta(minutes=5)  # a little slack for clock skew
    until = now + dt.timedelta(days=days)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_cert = (
        x509.CertificateBuilder()
        .subject_name(_name(CA_NAME))
        .issuer_name(_name(CA_NAME))
        .public_key(ca_key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now)
        .not_valid_after(until)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                key_cert_sign=True,
                crl_sign=True,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )  # fmt: skip
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key()), critical=False)
        .sign(ca_key, hashes.SHA256())
    )
    written = [d / "ca.pem", d / "ca.key"]
    _write_cert(written[0], ca_cert)
    _write_key(written[1], ca_key)
    alt = _alt_names(hosts)
    for role in ROLES:
        key = ec.generate_private_key(ec.SECP256R1())
        cert = (
            x509.CertificateBuilder()
            .subject_name(_name(role))
            .issuer_name(ca_cert.subject)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now)
            .not_valid_after(until)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(alt, critical=False)
            .add_extension(
                x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                critical=False,
            )
            .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False)
            .sign(ca_key, hashes.SHA256())
        )
        pem, key_path = d / f"{role}.pem", d / f"{role}.key"
        _write_cert(pem, cert)
        _write_key(key_path, key)
        written += [pem, key_path]
    return written
