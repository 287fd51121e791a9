#!/usr/bin/env bash
# servodrift: test of the nginx reverse-proxy example (deploy/nginx/).
#
#   tests/deploy/nginx_test.sh
#
# Renders deploy/nginx/servodrift.conf with this test's ports and a
# self-signed certificate (openssl), runs nginx as the current user from a
# temp prefix (nginx -p DIR -c DIR/nginx.conf, daemon off), in front of a
# `servodrift serve` on free ports, and checks through the proxy with
# `curl --cacert`:
#   - GET /healthz and /api/v1/runs; plain HTTP redirects to HTTPS;
#   - samples POSTed as CSV with the run's token, read back as CSV; a 4 MiB
#     batch (beyond nginx's in-memory body buffer) arrives whole;
#   - a 17 MiB body gets 413 from nginx (client_max_body_size), never reaching
#     servodrift;
#   - the Server-Sent Events route /api/v1/runs/{id}/live delivers an event
#     within 5 s of a sample being posted (curl -N);
#   - with nginx's stream module installed (libnginx-mod-stream): the TCP
#     ingest protocol over TLS through deploy/nginx/servodrift-stream.conf —
#     hello, samples, ack (without the module this check fails, saying so).
# Every process started is stopped on exit. Needs nginx, openssl, curl,
# python3 and the release binary (SERVODRIFT_BIN, default build/release/servodrift).
set -euo pipefail

cd "$(dirname "$0")/../.."

BIN=${SERVODRIFT_BIN:-build/release/servodrift}
[[ -x $BIN ]] || { echo "nginx_test: no binary at $BIN" >&2; exit 1; }
BIN=$(realpath "$BIN")
SERVODRIFT_BIN=$BIN # for serve_start
NGINX=${NGINX:-$(command -v nginx || echo /usr/sbin/nginx)}
for tool in "$NGINX" openssl curl python3; do
  command -v "$tool" >/dev/null || { echo "nginx_test: needs $tool" >&2; exit 1; }
done
STREAM_MODULE=/usr/lib/nginx/modules/ngx_stream_module.so

TMP=$(mktemp -d "${TMPDIR:-/tmp}/servodrift-nginx-test.XXXXXX")
SERVER_PID=
NGINX_PID=
SSE_PID=
# shellcheck source=tests/lib.sh
source tests/lib.sh
cleanup() {
  stop_pids "$SSE_PID" "$NGINX_PID" "$SERVER_PID"
  rm -rf "$TMP"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

free_ports() { # free_ports N: N distinct ports free on 127.0.0.1 just now
  python3 -c '
import socket, sys
socks = [socket.socket() for _ in range(int(sys.argv[1]))]
for s in socks: s.bind(("127.0.0.1", 0))
print(" ".join(str(s.getsockname()[1]) for s in socks))' "$1"
}

# --- servodrift --------------------------------------------------------------------
ADMIN=$(openssl rand -hex 32)
SERVODRIFT_ADMIN_TOKEN=$ADMIN serve_start "$TMP/server.log" --db "$TMP/servodrift.db" ||
  die "servodrift did not start"
SD_HTTP=$SERVE_HTTP
SD_INGEST=$SERVE_INGEST
DIRECT=http://$SD_HTTP

# --- certificate and nginx config ----------------------------------------------------
openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes -days 2 \
  -subj /CN=localhost -addext "subjectAltName=DNS:localhost,IP:127.0.0.1" \
  -keyout "$TMP/key.pem" -out "$TMP/cert.pem" 2>"$TMP/openssl.log" ||
  { cat "$TMP/openssl.log" >&2; die "openssl req failed"; }
read -r HTTPS_PORT HTTP_PORT INGEST_TLS_PORT < <(free_ports 3)

# render FILE: the example with this test's ports, certificate and names. The
# IPv6 listeners are dropped (the test binds loopback only).
render() {
  sed -e "s|/etc/ssl/certs/servodrift.example.org.pem|$TMP/cert.pem|" \
    -e "s|/etc/ssl/private/servodrift.example.org.key|$TMP/key.pem|" \
    -e "s|servodrift.example.org|localhost|g" \
    -e "s|server 127.0.0.1:8080;|server $SD_HTTP;|" \
    -e "s|server 127.0.0.1:7411;|server $SD_INGEST;|" \
    -e "s|listen 443 |listen 127.0.0.1:$HTTPS_PORT |" \
    -e "s|listen 80;|listen 127.0.0.1:$HTTP_PORT;|" \
    -e "s|listen 7412 |listen 127.0.0.1:$INGEST_TLS_PORT |" \
    -e '/listen \[::\]/d' "$1"
}
render deploy/nginx/servodrift.conf >"$TMP/servodrift.conf"
check "rendered http config: every placeholder replaced" \
  bash -c "! grep -vE '^\\s*#' '$TMP/servodrift.conf' | grep -nE 'example\\.org|:8080|listen (80|443)[ ;]'"
check "example: client_max_body_size is servodrift's 16 MiB body limit" \
  grep -qE '^\s*client_max_body_size 16m;' deploy/nginx/servodrift.conf
STREAM=0
if [[ -f $STREAM_MODULE ]]; then
  STREAM=1
  render deploy/nginx/servodrift-stream.conf >"$TMP/servodrift-stream.conf"
  check "rendered stream config: every placeholder replaced" \
    bash -c "! grep -vE '^\\s*#' '$TMP/servodrift-stream.conf' | grep -nE 'example\\.org|:7411|listen 7412'"
fi

mkdir -p "$TMP/tmp" "$TMP/logs"
{
  echo "worker_processes 1;"
  echo "daemon off;"
  echo "pid $TMP/nginx.pid;"
  echo "error_log $TMP/logs/error.log info;"
  # as root nginx would switch its worker to nobody, who cannot enter $TMP
  ((EUID == 0)) && echo "user root;"
  ((STREAM)) && echo "load_module $STREAM_MODULE;"
  echo "events { worker_connections 256; }"
  echo "http {"
  echo "  access_log $TMP/logs/access.log;"
  for t in client_body proxy fastcgi uwsgi scgi; do echo "  ${t}_temp_path $TMP/tmp/$t;"; done
  echo "  include $TMP/servodrift.conf;"
  echo "}"
  ((STREAM)) && echo "include $TMP/servodrift-stream.conf;"
} >"$TMP/nginx.conf"

"$NGINX" -p "$TMP" -e "$TMP/logs/error.log" -c "$TMP/nginx.conf" -t >"$TMP/nginx-t.log" 2>&1 ||
  { cat "$TMP/nginx-t.log" >&2; die "nginx -t rejects the rendered config"; }
pass "nginx -t accepts the rendered example"
"$NGINX" -p "$TMP" -e "$TMP/logs/error.log" -c "$TMP/nginx.conf" >"$TMP/nginx.out" 2>&1 &
NGINX_PID=$!

PROXY=https://localhost:$HTTPS_PORT
CURL=(curl -sS --cacert "$TMP/cert.pem" --resolve "localhost:$HTTPS_PORT:127.0.0.1" --max-time 30)
code=000
for ((i = 0; i < 100; i++)); do
  code=$("${CURL[@]}" -o /dev/null -w '%{http_code}' "$PROXY/healthz" 2>/dev/null) || code=000
  [[ $code == 200 ]] && break
  kill -0 "$NGINX_PID" 2>/dev/null || break
  sleep 0.1
done
[[ $code == 200 ]] || { cat "$TMP/nginx.out" "$TMP/logs/error.log" >&2; die "nginx does not proxy /healthz ($code)"; }

# --- basic proxying ----------------------------------------------------------------
check "GET /healthz through the proxy: 200, the certificate verified" test "$code" = 200
check "GET /healthz through the proxy: the same body as direct" \
  test "$("${CURL[@]}" "$PROXY/healthz")" = "$(curl -sS "$DIRECT/healthz")"
redirect=$(curl -sS -o /dev/null -w '%{http_code} %{redirect_url}' "http://127.0.0.1:$HTTP_PORT/api/v1/runs")
check "plain HTTP: 301 to https ($redirect)" bash -c "[[ '$redirect' == '301 https://'*'/api/v1/runs' ]]"

admin() { # admin METHOD PATH JSON: through the proxy with the admin token
  "${CURL[@]}" -X "$1" -H "Authorization: Bearer $ADMIN" -H 'Content-Type: application/json' \
    --data-binary "$3" "$PROXY$2"
}
admin POST /api/v1/tables '{"name": "T-nginx", "latitude_deg": 45}' >/dev/null
run=$(admin POST /api/v1/runs '{"gyro": "G-nginx", "table": "T-nginx"}')
RUN_ID=$(json_get id <<<"$run")
RUN_TOKEN=$(json_get ingest_token <<<"$run")
runs=$("${CURL[@]}" "$PROXY/api/v1/runs")
check "GET /api/v1/runs through the proxy lists run $RUN_ID" \
  python3 -c 'import json, sys; sys.exit(0 if any(r["id"] == int(sys.argv[2]) for r in json.loads(sys.argv[1])["runs"]) else 1)' \
  "$runs" "$RUN_ID"

# --- samples through the proxy -------------------------------------------------------
# Sample times: 4 days ago on (servodrift rejects t more than a day ahead).
T0=$(($(date +%s) - 4 * 86400))
post_csv() { # post_csv FILE: prints "HTTP-code body"
  "${CURL[@]}" -X POST -H "Authorization: Bearer $RUN_TOKEN" -H 'Content-Type: text/csv' \
    --data-binary "@$1" -w ' %{http_code}' "$PROXY/api/v1/runs/$RUN_ID/samples"
}
printf 't,theta_x,theta_y\n%d.000000,0.100000000,2.000000000\n%d.000000,0.100100000,2.000100000\n%d.000000,0.100200000,2.000200000\n' \
  "$T0" $((T0 + 1)) $((T0 + 2)) >"$TMP/small.csv"
out=$(post_csv "$TMP/small.csv")
check "POST 3 CSV samples with the run token: 200, accepted 3 ($out)" \
  bash -c "[[ '$out' == *'\"accepted\":3'*' 200' ]]"
out=$("${CURL[@]}" -X POST -H 'Content-Type: text/csv' --data-binary "@$TMP/small.csv" \
  -o /dev/null -w '%{http_code}' "$PROXY/api/v1/runs/$RUN_ID/samples")
check "POST samples without the token: 401 ($out)" test "$out" = 401
"${CURL[@]}" "$PROXY/api/v1/runs/$RUN_ID/samples?format=csv" >"$TMP/back.csv"
check "the samples read back through the proxy (CSV) are the ones posted" \
  python3 - "$TMP/small.csv" "$TMP/back.csv" <<'EOF'
import csv, sys
a, b = ([tuple(float(r[k]) for k in ("t", "theta_x", "theta_y")) for r in csv.DictReader(open(p))]
        for p in sys.argv[1:3])
sys.exit(0 if a == b else 1)
EOF
python3 - "$TMP/big.csv" "$((T0 + 10))" 100000 <<'EOF'
import sys
t0, n = int(sys.argv[2]), int(sys.argv[3])
with open(sys.argv[1], "w") as f:
    f.write("t,theta_x,theta_y\n")
    for i in range(n):
        f.write("%d.000000,%.9f,%.9f\n" % (t0 + i, 0.1 + i * 1e-7, 2.0 - i * 1e-7))
EOF
big_mib=$(awk -v s="$(stat -c %s "$TMP/big.csv")" 'BEGIN { printf "%.1f", s / 1048576 }')
out=$(post_csv "$TMP/big.csv")
check "POST a $big_mib MiB batch (100000 samples): 200, accepted 100000" \
  bash -c "[[ '$out' == *'\"accepted\":100000'*' 200' ]]"
samples=$("${CURL[@]}" "$PROXY/api/v1/runs/$RUN_ID" | json_get samples)
check "the run holds 100003 samples ($samples)" test "$samples" = 100003

# 17 MiB: refused by nginx from Content-Length, before servodrift sees it.
head -c $((17 * 1024 * 1024)) /dev/zero | tr '\0' 'x' >"$TMP/huge.bin"
code=$("${CURL[@]}" -X POST -H "Authorization: Bearer $RUN_TOKEN" -H 'Content-Type: text/csv' \
  --data-binary "@$TMP/huge.bin" -o "$TMP/huge.out" -D "$TMP/huge.hdr" -w '%{http_code}' \
  "$PROXY/api/v1/runs/$RUN_ID/samples" 2>/dev/null) || true
check "POST 17 MiB through the proxy: 413 ($code)" test "$code" = 413
check "the 413 is nginx's (Server: nginx, its HTML page)" \
  bash -c "grep -qi '^server: nginx' '$TMP/huge.hdr' && grep -q '413 Request Entity Too Large' '$TMP/huge.out'"
check "nginx logged the refused body" grep -q 'client intended to send too large body' "$TMP/logs/error.log"
samples=$("${CURL[@]}" "$PROXY/api/v1/runs/$RUN_ID" | json_get samples)
check "servodrift got nothing of it (still $samples samples)" test "$samples" = 100003

# --- Server-Sent Events --------------------------------------------------------------
"${CURL[@]/--max-time/--connect-timeout}" -N -D "$TMP/sse.hdr" --max-time 60 \
  "$PROXY/api/v1/runs/$RUN_ID/live" >"$TMP/sse.out" 2>"$TMP/sse.err" &
SSE_PID=$!
wait_until 5 grep -qs '^HTTP/[0-9.]* 200' "$TMP/sse.hdr" || true
check "SSE through the proxy: 200, text/event-stream" \
  bash -c "grep -q '^HTTP/[0-9.]* 200' '$TMP/sse.hdr' && grep -qi '^content-type: text/event-stream' '$TMP/sse.hdr'"
TS=$((T0 + 200000))
before=$(wc -c <"$TMP/sse.out")
printf 't,theta_x,theta_y\n%d.000000,0.3,2.3\n' "$TS" >"$TMP/one.csv"
t_post=$(date +%s.%N)
post_csv "$TMP/one.csv" >/dev/null
sse_has_sample() { tail -c "+$((before + 1))" "$TMP/sse.out" | grep -q "^data:.*$TS"; }
got=
wait_until 5 sse_has_sample && got=1
lag=$(awk -v a="$t_post" -v b="$(date +%s.%N)" 'BEGIN { printf "%.2f", b - a }')
check "SSE through the proxy: an event with the posted sample (t=$TS) within 5 s (${got:+after $lag s})" \
  test -n "$got"
stop_pids "$SSE_PID"
SSE_PID=

# --- TCP ingest over TLS (stream module) ---------------------------------------------
if ((STREAM)); then
  out=$(python3 - "$INGEST_TLS_PORT" "$TMP/cert.pem" "$RUN_ID" "$RUN_TOKEN" "$((T0 + 300000))" <<'EOF'
import json, socket, ssl, sys
port, cafile, run, token, t0 = int(sys.argv[1]), sys.argv[2], int(sys.argv[3]), sys.argv[4], int(sys.argv[5])
ctx = ssl.create_default_context(cafile=cafile)
with socket.create_connection(("127.0.0.1", port), timeout=10) as raw:
    with ctx.wrap_socket(raw, server_hostname="localhost") as s:
        f = s.makefile("rwb")
        f.write((json.dumps({"run": run, "token": token}) + "\n").encode())
        for i in range(3):
            f.write(("%d.000000,0.5,2.5\n" % (t0 + i)).encode())
        f.flush()
        hello = json.loads(f.readline())
        ack = {}
        while ack.get("count", 0) < 3:
            ack = json.loads(f.readline())
print(json.dumps({"hello": hello, "ack": ack}))
EOF
  ) || out="error: $out"
  check "TCP ingest over TLS through nginx's stream proxy: hello ok, 3 samples acked ($out)" \
    python3 -c 'import json, sys; j = json.loads(sys.argv[1]); sys.exit(0 if j["hello"].get("ok") and j["ack"].get("count") == 3 else 1)' "$out"
else
  fail "TCP ingest over TLS via deploy/nginx/servodrift-stream.conf: no nginx stream module ($STREAM_MODULE; apt-get install libnginx-mod-stream)"
fi

stop_pids "$NGINX_PID"
NGINX_PID=
if ((FAILS)); then
  echo "nginx_test: $FAILS check(s) FAILED"
  exit 1
fi
echo "nginx_test: all checks passed"
