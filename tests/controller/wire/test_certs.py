"""The secure bus's certificates (controller/wire/certs.py): what each file holds, and refusals."""

from __future__ import annotations

import ipaddress
import stat

import pytest
from cryptography import x509
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from controller.wire.certs import ROLES, CertificateError, cert_paths, make_certs


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    d = tmp_path_factory.mktemp("certs")
    make_certs(d, hosts=["robot.lab", "10.0.0.7"], days=30)
    return d


def _load(path) -> x509.Certificate:
    return x509.load_pem_x509_certificate(path.read_bytes())


def test_each_role_has_a_certificate_named_for_it_signed_by_the_authority(certs):
    ca = _load(certs / "ca.pem")
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    for role in ROLES:
        cert = _load(certs / f"{role}.pem")
        # the common name is what Zenoh's access control matches (cert_common_names)
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == role
        assert cert.issuer == ca.subject
        cert.verify_directly_issued_by(ca)  # raises if the signature does not verify
        assert not cert.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
        usage = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
        assert {ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH} <= set(usage)
        days = (cert.not_valid_after_utc - cert.not_valid_before_utc).days
        assert 29 <= days <= 30


def test_certificates_name_loopback_and_every_given_host(certs):
    alt = _load(certs / "controller.pem").extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert set(alt.get_values_for_type(x509.DNSName)) == {"localhost", "robot.lab"}
    assert set(alt.get_values_for_type(x509.IPAddress)) == {
        ipaddress.ip_address(a) for a in ("127.0.0.1", "::1", "10.0.0.7")
    }


def test_private_keys_are_owner_only_and_match_their_certificates(certs):
    from cryptography.hazmat.primitives import serialization

    for name in ("ca", *ROLES):
        key_path = certs / f"{name}.key"
        assert stat.S_IMODE(key_path.stat().st_mode) == 0o600
        key = serialization.load_pem_private_key(key_path.read_bytes(), password=None)
        assert isinstance(key, ec.EllipticCurvePrivateKey) and key.curve.name == "secp256r1"
        assert key.public_key() == _load(certs / f"{name}.pem").public_key()


def test_an_issued_directory_is_not_overwritten_without_force(certs):
    before = (certs / "ca.pem").read_bytes()
    with pytest.raises(CertificateError, match="--force"):
        make_certs(certs)
    assert (certs / "ca.pem").read_bytes() == before
    make_certs(certs, force=True)
    assert (certs / "ca.pem").read_bytes() != before


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [({"days": 0}, "days"), ({"days": 1.5}, "days"), ({"hosts": ["a b"]}, "host"), ({"hosts": [""]}, "host")],
)
def test_bad_options_are_refused_before_anything_is_written(tmp_path, kwargs, field):
    with pytest.raises(CertificateError, match=field):
        make_certs(tmp_path / "d", **kwargs)
    assert not (tmp_path / "d").exists()


def test_cert_paths_names_the_missing_file_and_how_to_make_it(tmp_path, certs):
    assert [p.name for p in cert_paths(certs, "rig")] == ["ca.pem", "rig.pem", "rig.key"]
    with pytest.raises(CertificateError, match=r"ca\.pem.*flexteleop certs"):
        cert_paths(tmp_path, "rig")
    with pytest.raises(CertificateError, match="role"):
        cert_paths(certs, "admin")
