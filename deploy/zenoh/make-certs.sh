#!/bin/sh
# A private CA and one certificate per process for deploy/zenoh/tls/*.json5 (TLS with mutual
# authentication; the router's access control matches the clients' common names).
#
#   deploy/zenoh/make-certs.sh OUT_DIR [ROUTER_NAME ...]
#
# OUT_DIR receives ca.pem (give it to every host), ca.key (keep it off the hosts), and
# <name>.pem / <name>.key for router, plant, explorer, learner, recorder and launcher (copy
# each process only its own pair). ROUTER_NAME: the host names and IP addresses the clients
# use in their tls/<router>:7447 endpoint (default: localhost 127.0.0.1); they become the
# router certificate's subjectAltNames, which clients check (verify_name_on_connect).
# Existing files are kept unless FORCE=1; certificates are valid for DAYS (default 825) days.
set -eu

out=${1:?usage: make-certs.sh OUT_DIR [ROUTER_NAME ...]}
shift
[ $# -gt 0 ] || set -- localhost 127.0.0.1
days=${DAYS:-825}
key="-newkey ec -pkeyopt ec_paramgen_curve:prime256v1"  # ECDSA P-256 keys (PKCS#8)
mkdir -p "$out"
umask 077

if [ ! -f "$out/ca.pem" ] || [ "${FORCE:-0}" = 1 ]; then
    openssl req -x509 $key -nodes -sha256 -days "$days" \
        -keyout "$out/ca.key" -out "$out/ca.pem" -subj "/CN=irl-ca" \
        -addext "basicConstraints=critical,CA:TRUE" \
        -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null
fi

san=""
for n in "$@"; do
    case $n in
        *[!0-9.]*) case $n in *:*) san="$san,IP:$n" ;; *) san="$san,DNS:$n" ;; esac ;;
        *) san="$san,IP:$n" ;;
    esac
done
san=${san#,}

issue() {  # issue NAME EXTENDED_KEY_USAGE SUBJECT_ALT_NAMES
    [ -f "$out/$1.pem" ] && [ "${FORCE:-0}" != 1 ] && return 0
    ext="$out/$1.ext"
    {
        echo "basicConstraints=critical,CA:FALSE"
        echo "keyUsage=critical,digitalSignature"
        echo "extendedKeyUsage=$2"
        echo "subjectAltName=$3"
    } >"$ext"
    openssl req $key -nodes -sha256 -keyout "$out/$1.key" -out "$out/$1.csr" \
        -subj "/CN=$1" 2>/dev/null
    openssl x509 -req -in "$out/$1.csr" -CA "$out/ca.pem" -CAkey "$out/ca.key" \
        -CAcreateserial -days "$days" -sha256 -extfile "$ext" -out "$out/$1.pem" 2>/dev/null
    rm -f "$out/$1.csr" "$ext"
}

issue router serverAuth,clientAuth "$san"
for p in plant explorer learner recorder launcher; do
    issue "$p" clientAuth "DNS:$p"
done
chmod 644 "$out"/*.pem
echo "certificates in $out: ca.pem and router, plant, explorer, learner, recorder, launcher"
