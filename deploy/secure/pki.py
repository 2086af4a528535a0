"""A private certificate authority and one certificate per identity, with the `cryptography` package.

The layout under a PKI folder (keys mode 0600, folders 0700):

    ca.pem, ca.key                       the CA (the key signs new identities; it never leaves this host)
    <identity>/ca.pem                    a copy of the CA certificate (what each identity trusts)
    <identity>/cert.pem, <identity>/key.pem
                                         the identity's certificate (CN = its name) and ECDSA P-256 key

One folder per identity, so a container mounts only its own.  The router's certificate names
the hosts clients dial (`localhost`, `127.0.0.1`, `router` and any given); Zenoh checks that
name on connect.  Writing again keeps what is there: the CA and every certificate that still
exists are reused, so re-running a bring-up does not invalidate certificates handed out.

>>> import tempfile
>>> root = Path(tempfile.mkdtemp())
>>> write_pki(root, ["router", "client"])
['router', 'client']
>>> common_name((root / "client" / "cert.pem").read_bytes()), oct((root / "client" / "key.pem").stat().st_mode & 0o777)
('client', '0o600')
"""

from __future__ import annotations

import datetime
import ipaddress
import os
from pathlib import Path

from cryptography import x509
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

ROUTER = "router"
ROUTER_HOSTS = ("localhost", "127.0.0.1", "::1", "router")  # the names clients dial: loopback and compose's
VALID_DAYS = 825  # the longest validity TLS clients commonly accept for a leaf certificate


def write_pki(root: Path, identities, hosts=()) -> list[str]:
    """Make (or keep) the CA under `root` and a certificate for each identity; returns the identities.
    `hosts`: more names or addresses the router is reached by (other hosts of a deployment)."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True, mode=0o700)
    ca_key, ca_cert = _ca(root)
    ca_pem = ca_cert.public_bytes(serialization.Encoding.PEM)
    for name in identities:
        folder = root / name
        folder.mkdir(exist_ok=True, mode=0o700)
        (folder / "ca.pem").write_bytes(ca_pem)
        cert_file = folder / "cert.pem"
        if cert_file.exists() and (folder / "key.pem").exists() and _issued_by(cert_file, ca_cert):
            continue
        key = ec.generate_private_key(ec.SECP256R1())
        names = (*ROUTER_HOSTS, *hosts) if name == ROUTER else ()
        cert = _issue(ca_key, ca_cert, name, key, names)
        _write_key(folder / "key.pem", key)
        cert_file.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return list(identities)


def common_name(cert_pem: bytes) -> str:
    """The subject CN of a PEM certificate (what the router's access control matches)."""
    cert = x509.load_pem_x509_certificate(cert_pem)
    return cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value


def _ca(root: Path):
    key_file, cert_file = root / "ca.key", root / "ca.pem"
    if key_file.exists() and cert_file.exists():
        key = serialization.load_pem_private_key(key_file.read_bytes(), password=None)
        return key, x509.load_pem_x509_certificate(cert_file.read_bytes())
    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "scott-dt CA")])
    now = datetime.datetime.now(datetime.timezone.utc)
    cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name).public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5)).not_valid_after(now + datetime.timedelta(days=3650))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                         content_commitment=False, key_encipherment=False, data_encipherment=False,
                                         key_agreement=False, encipher_only=False, decipher_only=False), critical=True)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
            .sign(key, hashes.SHA256()))
    _write_key(key_file, key)
    cert_file.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return key, cert


def _issue(ca_key, ca_cert, name: str, key, hosts) -> x509.Certificate:
    """A v3 leaf certificate: CN = name; the router's also names its hosts (serverAuth), every one clientAuth."""
    now = datetime.datetime.now(datetime.timezone.utc)
    builder = (x509.CertificateBuilder()
               .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)]))
               .issuer_name(ca_cert.subject).public_key(key.public_key())
               .serial_number(x509.random_serial_number())
               .not_valid_before(now - datetime.timedelta(minutes=5))
               .not_valid_after(now + datetime.timedelta(days=VALID_DAYS))
               .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
               .add_extension(x509.KeyUsage(digital_signature=True, key_encipherment=False, key_cert_sign=False,
                                            content_commitment=False, data_encipherment=False, key_agreement=True,
                                            crl_sign=False, encipher_only=False, decipher_only=False), critical=True)
               .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False))
    usages = [ExtendedKeyUsageOID.CLIENT_AUTH]
    if hosts:  # a router: a server to clients, and a client to the routers it meshes with
        usages.insert(0, ExtendedKeyUsageOID.SERVER_AUTH)
        builder = builder.add_extension(x509.SubjectAlternativeName([_san(h) for h in hosts]), critical=False)
    else:  # rustls wants a SAN on every end-entity certificate it parses; a client's names itself
        builder = builder.add_extension(x509.SubjectAlternativeName([x509.DNSName(name)]), critical=False)
    builder = builder.add_extension(x509.ExtendedKeyUsage(usages), critical=False)
    return builder.sign(ca_key, hashes.SHA256())


def _san(host: str):
    try:
        return x509.IPAddress(ipaddress.ip_address(host))
    except ValueError:
        return x509.DNSName(host)


def _issued_by(cert_file: Path, ca_cert) -> bool:
    cert = x509.load_pem_x509_certificate(cert_file.read_bytes())
    try:
        cert.verify_directly_issued_by(ca_cert)  # signed by this CA, not one of the same name made before
    except (ValueError, TypeError, InvalidSignature):
        return False
    return cert.not_valid_after_utc > datetime.datetime.now(datetime.timezone.utc) + datetime.timedelta(days=1)


def _write_key(path: Path, key) -> None:
    """A PKCS#8 PEM private key, created with mode 0600 (never readable by others, not even briefly)."""
    data = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())
    path.unlink(missing_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
