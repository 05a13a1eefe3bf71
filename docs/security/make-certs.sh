#!/bin/sh
# A private certificate authority and the certificates of one deployment, for TLS and mutual TLS.
#
#   sh docs/security/make-certs.sh DIR SERVER_NAME [CLIENT_NAME ...]
#
# writes into DIR (created, mode 700):
#   ca.pem, ca-key.pem                  an EC P-256 CA (keep ca-key.pem offline once you are done)
#   server.pem, server-key.pem          the listener's certificate: subjectAltName DNS:SERVER_NAME
#                                       (and IP:SERVER_NAME when it is an address; 127.0.0.1 and ::1 too
#                                       when it is localhost), extendedKeyUsage serverAuth
#   CLIENT.pem, CLIENT-key.pem          one client certificate per CLIENT_NAME: CN=CLIENT_NAME (what
#                                       an ACL's cert_common_names matches), extendedKeyUsage clientAuth
# Certificates are valid for 825 days.  Private keys are written with mode 600.
set -eu
if [ "$#" -lt 2 ]; then
    echo "usage: $0 DIR SERVER_NAME [CLIENT_NAME ...]" >&2
    exit 2
fi
dir=$1
server=$2
shift 2
for name in "$@"; do
    case "$name" in
        ""|ca|server|*[!A-Za-z0-9_.-]*) echo "$0: invalid client name '$name'" >&2; exit 2 ;;
    esac
done
umask 077
mkdir -p "$dir"
days=825

# quiet: what a command prints is shown only when it fails
quiet() {
    out=$("$@" 2>&1) || { printf '%s\n' "$out" >&2; exit 1; }
}

quiet openssl req -x509 -new -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -days "$days" \
    -subj "/CN=tma private CA" -keyout "$dir/ca-key.pem" -out "$dir/ca.pem" \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign"

# sign FILE COMMON_NAME EXTENSIONS: FILE.pem and FILE-key.pem, a key and a certificate signed by the CA
sign() {
    printf '%s\n' "$3" > "$dir/$1.ext"
    quiet openssl req -new -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -subj "/CN=$2" \
        -keyout "$dir/$1-key.pem" -out "$dir/$1.csr"
    quiet openssl x509 -req -in "$dir/$1.csr" -CA "$dir/ca.pem" -CAkey "$dir/ca-key.pem" -CAcreateserial \
        -days "$days" -extfile "$dir/$1.ext" -out "$dir/$1.pem"
    rm -f "$dir/$1.csr" "$dir/$1.ext"
}

case "$server" in
    localhost) san="DNS:localhost,IP:127.0.0.1,IP:::1" ;;
    *[!0-9.]*) case "$server" in *:*) san="IP:$server" ;; *) san="DNS:$server" ;; esac ;;
    *) san="IP:$server" ;;
esac
sign server "$server" "basicConstraints=CA:FALSE
keyUsage=critical,digitalSignature
extendedKeyUsage=serverAuth
subjectAltName=$san"
for name in "$@"; do
    sign "$name" "$name" "basicConstraints=CA:FALSE
keyUsage=critical,digitalSignature
extendedKeyUsage=clientAuth"
done
rm -f "$dir/ca.srl"
echo "certificates for $server${1:+ and $*} in $dir"
