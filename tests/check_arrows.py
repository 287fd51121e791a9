#!/usr/bin/env python3
"""The arrows between servodrift's rooms, checked on CMake's target graph.

Usage:
  tests/check_arrows.py               configure the source tree into a scratch
                                      directory (libraries only, no tests) with
                                      `cmake --graphviz` and check its graph
  tests/check_arrows.py --dot FILE    check a graph written by `cmake --graphviz`
  tests/check_arrows.py --self-test   check the table, then show that the
                                      check fails on graphs with a wrong arrow

Every library and executable of the build that is named servodrift* must be
listed in ALLOWED (a new room gets a row), and links (PUBLIC or PRIVATE: a
static library's private dependencies are linked into its users all the same)
only what its row allows. NEVER lists what must not be reached even
transitively; it is implied by ALLOWED and kept to make the intent readable
and widening ALLOWED by mistake loud. server/ARCHITECTURE.md explains the
rooms; this table is the one place the arrows are written.

Exit status 0 when the graph obeys the table, 1 when it does not, 2 on a
usage or configure error. Python 3 standard library only.
"""

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile

# Third-party targets by the name CMake gives them.
EIGEN = "Eigen3::Eigen"
JSON = "nlohmann_json::nlohmann_json"
SQLITE = "SQLite::SQLite3"
BOOST = "Boost::headers"  # Asio and Beast (header-only)
SSL = "OpenSSL::SSL"
CRYPTO = "OpenSSL::Crypto"
SPDLOG = "spdlog::spdlog"
CLI11 = "CLI11::CLI11"
THREADS = "Threads::Threads"
DATE_TZ = "date::date-tz"  # Howard Hinnant's date/tz.h on the OS tzdb


def lib(room):
    return "servodrift_" + room


# target -> what it may link directly (server/ARCHITECTURE.md, "Arrows").
ALLOWED = {
    lib("core"): {EIGEN},
    lib("version"): set(),
    lib("wire"): {lib("core"), JSON},
    lib("metrics"): set(),
    lib("tls"): {lib("core"), BOOST, SSL, CRYPTO},
    lib("storage"): {lib("core"), lib("wire"), lib("metrics"), SQLITE, CRYPTO, SPDLOG, THREADS},
    lib("reports"): {lib("core"), lib("wire"), lib("storage"), lib("version"), JSON, CRYPTO, SPDLOG,
                     THREADS, DATE_TZ},
    lib("campaigns"): {lib("core"), lib("wire"), lib("storage"), lib("reports"), lib("metrics"),
                       JSON, SPDLOG, THREADS},
    lib("net"): {lib("core"), lib("wire"), lib("metrics"), lib("tls"), lib("version"), JSON, BOOST,
                 CRYPTO, SPDLOG, THREADS},
    lib("ingest"): {lib("core"), lib("wire"), lib("storage"), lib("metrics"), lib("tls"),
                    lib("net"), BOOST, SPDLOG, THREADS},
    lib("api"): {lib("core"), lib("wire"), lib("storage"), lib("reports"), lib("campaigns"),
                 lib("metrics"), lib("net"), lib("version"), JSON, BOOST, SPDLOG, THREADS},
    lib("client"): {lib("core"), lib("wire"), lib("tls"), SSL, CRYPTO, THREADS},
    lib("app"): {lib("core"), lib("wire"), lib("metrics"), lib("tls"), lib("storage"),
                 lib("reports"), lib("campaigns"), lib("net"), lib("ingest"), lib("api"),
                 lib("client"), lib("version"), JSON, BOOST, SPDLOG, CLI11, THREADS},
    "servodrift": {lib("app")},  # the executable: a thin main
}

# target -> what it must never reach, directly or through others.
NEVER = {
    lib("core"): set(ALLOWED) | {JSON, SQLITE, BOOST, SSL, CRYPTO, SPDLOG, CLI11, THREADS},
    lib("wire"): {SQLITE, BOOST, SSL, CRYPTO, lib("storage"), lib("net")},
    lib("metrics"): {SQLITE, BOOST, SSL, CRYPTO},
    lib("storage"): {BOOST, SSL, lib("net"), lib("tls"), lib("reports"), lib("campaigns")},
    lib("reports"): {BOOST, lib("net"), lib("campaigns"), lib("api")},
    lib("campaigns"): {BOOST, lib("net"), lib("api")},
    lib("net"): {SQLITE, lib("storage"), lib("api"), lib("ingest")},
    lib("client"): {SQLITE, lib("storage"), lib("net")},  # no database, no HTTP server
}
# Nothing but the executable links the application.
for _target in ALLOWED:
    if _target != "servodrift":
        NEVER.setdefault(_target, set()).add(lib("app"))

NODE_RE = re.compile(r'^\s*"(node\d+)"\s*\[\s*label\s*=\s*"([^"]+)"')
EDGE_RE = re.compile(r'^\s*"(node\d+)"\s*->\s*"(node\d+)"')


def parse_dot(text):
    """Returns {target: set(direct dependencies)} of a `cmake --graphviz` file."""
    names, edges = {}, []
    for line in text.splitlines():
        m = NODE_RE.match(line)
        if m:
            names[m.group(1)] = m.group(2)
            continue
        m = EDGE_RE.match(line)
        if m:
            edges.append((m.group(1), m.group(2)))
    graph = {name: set() for name in names.values()}
    for a, b in edges:
        graph[names[a]].add(names[b])
    return graph


def reachable(graph, start):
    seen, todo = set(), list(graph.get(start, ()))
    while todo:
        t = todo.pop()
        if t not in seen:
            seen.add(t)
            todo.extend(graph.get(t, ()))
    return seen


def check(graph):
    """The violations of the table in `graph`, as readable lines."""
    problems = []
    ours = sorted(t for t in graph if t.startswith("servodrift"))
    for target in ours:
        if target not in ALLOWED:
            problems.append(f"{target}: not in the arrow table (tests/check_arrows.py ALLOWED)")
    for target in sorted(ALLOWED):
        if target not in graph:
            problems.append(f"{target}: in the arrow table but not a target of the build")
            continue
        for dep in sorted(graph[target] - ALLOWED[target]):
            problems.append(f"{target} -> {dep}: not an allowed arrow")
        reach = reachable(graph, target)
        for dep in sorted(reach & NEVER.get(target, set())):
            problems.append(f"{target} reaches {dep}: forbidden (NEVER)")
    return problems


def graphviz_of_source(source_dir):
    """Configures source_dir (libraries only) into a scratch dir; the .dot text."""
    if shutil.which("cmake") is None:
        raise RuntimeError("cmake not found")
    with tempfile.TemporaryDirectory(prefix="servodrift-arrows-") as tmp:
        dot = os.path.join(tmp, "targets.dot")
        cmd = ["cmake", "-S", source_dir, "-B", os.path.join(tmp, "build"),
               "-DSERVODRIFT_BUILD_TESTS=OFF", "-DSERVODRIFT_BUILD_BENCH=OFF",
               "-DSERVODRIFT_FUZZ=OFF", f"--graphviz={dot}"]
        run = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        if run.returncode != 0:
            raise RuntimeError("configure failed:\n" + run.stdout[-4000:])
        with open(dot, encoding="utf-8") as f:
            return f.read()


def self_test():
    """The table is consistent, a graph built from it passes, and each planted
    wrong arrow fails. Returns an exit status."""
    failures = []
    for target, allowed in ALLOWED.items():
        bad = allowed & NEVER.get(target, set())
        if bad:
            failures.append(f"table: {target} both allows and forbids {sorted(bad)}")
    good = {t: set(deps) for t, deps in ALLOWED.items()}
    for deps in list(good.values()):
        for d in deps:
            good.setdefault(d, set())
    if check(good):
        failures.append("the table's own graph fails: " + "; ".join(check(good)))
    planted = [
        (lib("client"), SQLITE),          # the feed client opening a database
        (lib("storage"), BOOST),          # SQL code pulling in Asio/Beast
        (lib("wire"), lib("storage")),    # a format knowing the store
        (lib("core"), JSON),              # numerics doing I/O
        (lib("net"), lib("app")),         # anything linking the application
        (lib("reports"), lib("campaigns")),  # the cycle broken in the split
    ]
    for target, dep in planted:
        bad = {t: set(d) for t, d in good.items()}
        bad[target].add(dep)
        if not check(bad):
            failures.append(f"planted {target} -> {dep} was not caught")
    # A transitive reach: client -> tls is allowed, tls -> SQLite is not, and
    # the client must not reach SQLite through it either.
    bad = {t: set(d) for t, d in good.items()}
    bad[lib("tls")].add(SQLITE)
    found = check(bad)
    if not any("servodrift_client reaches SQLite::SQLite3" in p for p in found):
        failures.append("transitive client -> tls -> SQLite was not caught")
    # An unknown room must be added to the table.
    bad = {t: set(d) for t, d in good.items()}
    bad["servodrift_newroom"] = {lib("core")}
    if not check(bad):
        failures.append("a target missing from the table was not caught")
    for f in failures:
        print("self-test: " + f)
    if failures:
        return 1
    print(f"self-test: ok ({len(planted) + 2} planted violations caught)")
    return 0


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dot", help="a graph written by cmake --graphviz")
    ap.add_argument("--source-dir", default=os.path.join(os.path.dirname(__file__), ".."))
    ap.add_argument("--self-test", action="store_true")
    args = ap.parse_args()
    if args.self_test:
        return self_test()
    try:
        if args.dot:
            with open(args.dot, encoding="utf-8") as f:
                text = f.read()
        else:
            text = graphviz_of_source(os.path.abspath(args.source_dir))
    except (OSError, RuntimeError) as e:
        print(f"check_arrows: {e}", file=sys.stderr)
        return 2
    graph = parse_dot(text)
    problems = check(graph)
    for p in problems:
        print("wrong arrow: " + p)
    ours = [t for t in graph if t.startswith("servodrift")]
    if problems:
        print(f"check_arrows: {len(problems)} problem(s) in {len(ours)} targets")
        return 1
    edges = sum(len(graph[t]) for t in ours)
    print(f"check_arrows: {len(ours)} targets, {edges} arrows, all allowed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
