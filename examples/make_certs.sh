#!/bin/sh
# Certificates for snapcnc over mutual TLS (docs/security.md "TLS"): a certificate
# authority and one certificate for the machine's hosts, signed by it.
#
#   sh examples/make_certs.sh OUTDIR [HOST_OR_IP ...]     (default: 127.0.0.1 localhost)
#
# Then, in the machine file:  [bus] endpoint = "tls/HOST:7447"
#   tls_ca = "OUTDIR/ca.pem"  tls_cert = "OUTDIR/machine.pem"  tls_key = "OUTDIR/machine.key"
# Copy the three files to every host of the machine; keep machine.key and ca.key private.
set -eu
out=${1:?usage: make_certs.sh OUTDIR [HOST_OR_IP ...]}
shift
[ $# -gt 0 ] || set -- 127.0.0.1 localhost
mkdir -p "$out"
san=""
for h in "$@"; do
  case $h in
    *[!0-9.]*) san="${san:+$san,}DNS:$h" ;;
    *) san="${san:+$san,}IP:$h" ;;
  esac
done
openssl req -x509 -newkey rsa:2048 -nodes -days 3650 -subj "/CN=snapcnc CA" \
  -keyout "$out/ca.key" -out "$out/ca.pem" 2>/dev/null
openssl req -newkey rsa:2048 -nodes -subj "/CN=snapcnc machine" \
  -keyout "$out/machine.key" -out "$out/machine.csr" 2>/dev/null
printf "subjectAltName=%s\nextendedKeyUsage=serverAuth,clientAuth\n" "$san" > "$out/ext.cnf"
openssl x509 -req -in "$out/machine.csr" -CA "$out/ca.pem" -CAkey "$out/ca.key" \
  -CAcreateserial -days 3650 -extfile "$out/ext.cnf" -out "$out/machine.pem" 2>/dev/null
rm -f "$out/machine.csr" "$out/ext.cnf" "$out/ca.srl"
chmod 600 "$out/ca.key" "$out/machine.key"
echo "made $out/ca.pem, $out/machine.pem, $out/machine.key for $san"
