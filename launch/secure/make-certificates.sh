#!/bin/sh
# Makes the certificates of a secured run (docs/security.md):
#
#   sh launch/secure/make-certificates.sh [DIR] [ADDRESS...]
#
# DIR (default launch/secure/certs) receives a certificate authority for
# the run (ca.pem, ca-key.pem) and, signed by it, one certificate and key
# per role: launcher (the hub: it serves TLS), worker and observer (they
# show theirs: mutual TLS). The launcher's certificate names localhost,
# 127.0.0.1 and each ADDRESS (an IP address or a DNS name other hosts use
# to reach it). Keys never leave DIR; nothing here is committed.
set -eu
dir=${1:-launch/secure/certs}
[ $# -gt 0 ] && shift
mkdir -p "$dir"
umask 077
names="DNS:localhost,IP:127.0.0.1"
for address in "$@"; do
    case $address in
        *[!0-9.:]*) names="$names,DNS:$address" ;;
        *) names="$names,IP:$address" ;;
    esac
done
days=825
openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes \
    -keyout "$dir/ca-key.pem" -out "$dir/ca.pem" -days "$days" \
    -subj "/CN=platoon run CA" 2>/dev/null
for role in launcher worker observer; do
    openssl req -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes \
        -keyout "$dir/$role-key.pem" -out "$dir/$role.csr" -subj "/CN=$role" 2>/dev/null
    # Every role may serve and show its certificate: a worker may also be
    # the one that listens (docs/security.md, across machines).
    printf 'subjectAltName=%s\nextendedKeyUsage=serverAuth,clientAuth\nbasicConstraints=CA:FALSE\n' \
        "$names" > "$dir/$role.ext"
    openssl x509 -req -in "$dir/$role.csr" -CA "$dir/ca.pem" -CAkey "$dir/ca-key.pem" \
        -CAcreateserial -out "$dir/$role.pem" -days "$days" -extfile "$dir/$role.ext" 2>/dev/null
    rm "$dir/$role.csr" "$dir/$role.ext"
done
rm -f "$dir/ca.srl"
echo "certificates for launcher, worker and observer in $dir (names: $names)"
