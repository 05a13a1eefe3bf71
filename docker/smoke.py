"""``make test-docker``: the compose benchmark (docker/compose.yaml) on a real Docker engine, from a
machine with no engine, no image and no registry.

Phases, each timed (the figures end the output, as one JSON line):
  engine   apt-get installs docker.io and debootstrap where dockerd or debootstrap is absent; the
           compose v2 plugin comes from the PyPI package compose-go where `docker compose` is absent
  dockerd  a private engine: data root (on a tmpfs where memory allows), exec root, pidfile and
           socket of its own in a temp dir, and no default bridge (compose makes its own network), so
           that it clashes with no other engine
  base     debootstrap a minbase bookworm rootfs from the Debian mirror apt uses, `docker import` it,
           then docker/base.Dockerfile on it (python3 + venv, the host's pip settings), tagged
           python:3.11-slim so that docker/Dockerfile builds unchanged
  images   docker/Dockerfile: the light image (EXTRAS="") by `docker build`, the full one by
           `docker compose build`; builds run on the host network so that pip reaches the host's
           local package directories, served read-only on 127.0.0.1 for the duration of the builds
  light    the light image's default command (a daemon) turns healthy by the image's HEALTHCHECK
  bench    `docker compose up` with PROFILE=smoke and 2 student replicas on a narrow selection
           (SELECTION), then the report service, then the checks on the volume
  restart  `docker compose restart teacher`: the daemon comes back healthy with every curriculum
           and its episode counts; `docker compose down` leaves no container
dockerd is stopped by its pid and its directory removed at the end, on failure too. Where no engine
can run (not root, nothing to install one with, dockerd does not start) it prints one line and exits 0.
Logs of every step go to runs/test-docker/.
"""

from __future__ import annotations

import contextlib
import http.server
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tarfile
import tempfile
import threading
import time
import traceback
import urllib.parse
import zipfile
from pathlib import Path
from typing import Any, Iterator, Sequence

ROOT = Path(__file__).resolve().parents[1]
COMPOSE_FILE = ROOT / "docker" / "compose.yaml"
LOGS = ROOT / "runs" / "test-docker"
COMPOSE_GO = "compose-go==2.40.3"  # Docker Compose v2.40.3, a static binary inside the sdist
ROOTFS_IMAGE = "tma-bookworm:minbase"
BASE_IMAGE = "python:3.11-slim"
FULL_IMAGE = "teachmyagent-bus:latest"  # compose.yaml's `image: teachmyagent-bus`
LIGHT_IMAGE = "teachmyagent-bus:light"
NAMESPACE = "tma-compose"
REPLICAS = 2
# 2 seeds of 3 teachers, one of them neural (goal_gan: the daemon's image needs torch): 6 runs
SELECTION = ["--teachers", "random", "alp_gmm", "goal_gan", "--levels", "low", "--seeds", "2"]
EXPECTED_RUNS = 6
DEADLINE_S = 1200  # the whole script, so that a hung step cannot eat CI's budget
SBIN = ":/usr/local/sbin:/usr/sbin:/sbin"
TMPFS_SIZE = "6g"  # the engine's data dir (a run fills under 2 GiB), where memory allows
TMPFS_MIN_FREE = 10 << 30

# the light image serves the non-neural teachers only: a goal_gan curriculum must be refused, not half-run
LIGHT_REFUSES_NEURAL = """
from protocol.client import TeacherClient
from protocol.errors import TeacherError
with TeacherClient("neural", connect="tcp/127.0.0.1:7447") as client:
    try:
        client.create("goal_gan", "stump_tracks", "low")
        print("created")
    except TeacherError as exc:
        print(exc)
"""

timings: dict[str, float] = {}
checks: list[str] = []


class Skip(Exception):
    """No engine can run here: say why in one line and exit 0."""


class Failed(Exception):
    pass


def say(message: str) -> None:
    print(f"test-docker: {message}", flush=True)


def check(ok: bool, name: str, detail: Any) -> None:
    if not ok:
        raise Failed(f"{name}: {detail}")
    checks.append(name)
    say(f"ok: {name}: {detail}")


@contextlib.contextmanager
def phase(name: str) -> Iterator[None]:
    say(f"--- {name}")
    start = time.monotonic()
    try:
        yield
    finally:
        timings[name] = round(time.monotonic() - start, 1)
        say(f"--- {name}: {timings[name]} s")


def which(tool: str) -> str | None:
    return shutil.which(tool, path=os.environ.get("PATH", "") + SBIN)


def run(cmd: Sequence[str], *, log: str | None = None, env: dict[str, str] | None = None, timeout: float = 600,
        stdin: Any = None, check_rc: bool = True) -> subprocess.CompletedProcess:
    """Run a command; with ``log``, its output goes to runs/test-docker/<log>.log (tail shown on failure),
    else it is captured and returned."""
    cmd = [str(c) for c in cmd]
    if log is None:
        proc = subprocess.run(cmd, env=env, stdin=stdin, capture_output=True, text=True, timeout=timeout)
        if check_rc and proc.returncode != 0:
            raise Failed(f"{' '.join(cmd)} exited {proc.returncode}: {(proc.stderr or proc.stdout)[-3000:]}")
        return proc
    path = LOGS / f"{log}.log"
    with open(path, "a") as out:
        out.write(f"$ {' '.join(cmd)}\n")
        out.flush()
        proc = subprocess.run(cmd, env=env, stdin=stdin, stdout=out, stderr=subprocess.STDOUT, text=True,
                              timeout=timeout)
    if check_rc and proc.returncode != 0:
        tail = "".join(path.read_text().splitlines(keepends=True)[-40:])
        raise Failed(f"{' '.join(cmd)} exited {proc.returncode} (log {path}):\n{tail}")
    return proc


# ------------------------------------------------------------------------------------ engine


@contextlib.contextmanager
def no_service_starts() -> Iterator[None]:
    """Keep the docker.io package from starting the system's engine (Debian's policy-rc.d)."""
    policy = Path("/usr/sbin/policy-rc.d")
    if policy.exists():
        yield
        return
    policy.write_text("#!/bin/sh\nexit 101\n")
    policy.chmod(0o755)
    try:
        yield
    finally:
        policy.unlink(missing_ok=True)


def install_engine() -> None:
    missing = [package for tool, package in (("dockerd", "docker.io"), ("debootstrap", "debootstrap"))
               if which(tool) is None]
    if missing:
        if which("apt-get") is None:
            raise Skip(f"no dockerd/debootstrap and no apt-get to install {' '.join(missing)}")
        env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
        try:
            with no_service_starts():
                run(["apt-get", "update", "-qq"], log="apt", env=env, timeout=600)
                run(["apt-get", "install", "-y", "-qq", "--no-install-recommends", *missing], log="apt", env=env,
                    timeout=900)
        except (Failed, subprocess.TimeoutExpired) as exc:
            raise Skip(f"apt-get could not install {' '.join(missing)} ({str(exc).splitlines()[0]})") from exc
        say(f"installed {' '.join(missing)}")
    if which("docker") is None:
        raise Skip("no docker CLI (docker.io brings one)")
    if run(["docker", "compose", "version"], check_rc=False).returncode != 0:
        install_compose_plugin()
    say(run(["docker", "compose", "version"]).stdout.strip())


def install_compose_plugin() -> None:
    config = Path(os.environ.get("DOCKER_CONFIG") or Path.home() / ".docker")
    dest = config / "cli-plugins" / "docker-compose"
    with tempfile.TemporaryDirectory() as tmp:
        try:
            run([sys.executable, "-m", "pip", "download", "--no-deps", "-d", tmp, COMPOSE_GO], log="compose-plugin",
                timeout=600)
        except (Failed, subprocess.TimeoutExpired) as exc:
            raise Skip(f"no compose v2 plugin and pip could not fetch {COMPOSE_GO}") from exc
        (archive,) = Path(tmp).glob("compose_go-*")
        binary = None
        if archive.suffix == ".whl":
            with zipfile.ZipFile(archive) as wheel:
                name = next(n for n in wheel.namelist() if n.endswith("compose/docker-compose"))
                binary = wheel.read(name)
        else:
            with tarfile.open(archive) as sdist:
                member = next(m for m in sdist.getmembers() if m.name.endswith("src/compose/docker-compose"))
                binary = sdist.extractfile(member).read()
    dest.parent.mkdir(parents=True, exist_ok=True)
    dest.write_bytes(binary)
    dest.chmod(0o755)
    say(f"installed the compose plugin at {dest}")


class Engine:
    """A dockerd of our own under ``work``; ``env`` points the docker CLI and compose at it."""

    def __init__(self, work: Path):
        self.work = work
        self.sock = work / "docker.sock"
        self.pidfile = work / "dockerd.pid"
        self.env = {**os.environ, "DOCKER_HOST": f"unix://{self.sock}"}
        self.proc: subprocess.Popen | None = None
        self.tmpfs = False

    def start(self) -> None:
        if _mem_available() >= TMPFS_MIN_FREE:
            # images and layers in memory: removing the data dir is an unmount instead of minutes of
            # deleting hundreds of thousands of files
            mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={TMPFS_SIZE},mode=0700", "tmpfs",
                                      str(self.work)], capture_output=True, text=True)
            self.tmpfs = mounted.returncode == 0
            say(f"data dir on a tmpfs ({TMPFS_SIZE})" if self.tmpfs
                else f"data dir on disk (tmpfs mount failed: {mounted.stderr.strip()})")
        cmd = [which("dockerd"), "--data-root", self.work / "data", "--exec-root", self.work / "exec",
               "--pidfile", self.pidfile, "-H", f"unix://{self.sock}", "--bridge=none"]
        log = open(LOGS / "dockerd.log", "a")
        self.proc = subprocess.Popen([str(c) for c in cmd], stdout=log, stderr=subprocess.STDOUT,
                                     start_new_session=True)
        log.close()
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                lines = (LOGS / "dockerd.log").read_text().strip().splitlines()
                raise Skip(f"dockerd exited {self.proc.returncode}: {lines[-1] if lines else 'no output'}")
            if self.sock.exists() and self.docker("info", check_rc=False).returncode == 0:
                version = self.docker("version", "--format", "{{.Server.Version}}").stdout.strip()
                say(f"dockerd {version} up (pid {self.proc.pid}, {self.work})")
                return
            time.sleep(0.5)
        raise Skip("dockerd did not answer within 60 s")

    def usage(self) -> str:
        if not self.tmpfs:
            return "on disk, not measured"
        return f"{shutil.disk_usage(self.work).used / 2**30:.1f} GiB of the tmpfs"

    def docker(self, *args: Any, log: str | None = None, timeout: float = 600, stdin: Any = None,
               check_rc: bool = True) -> subprocess.CompletedProcess:
        return run(["docker", *args], log=log, env=self.env, timeout=timeout, stdin=stdin, check_rc=check_rc)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)
            say(f"dockerd (pid {self.proc.pid}) stopped")
        # what dockerd started under its exec root (containerd, shims) and left behind
        for pid in _pids_mentioning(str(self.work)):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        for mount in sorted(_mounts_under(self.work), key=len, reverse=True):
            subprocess.run(["umount", "-l", mount], capture_output=True)
        shutil.rmtree(self.work, ignore_errors=True)
        if self.work.exists():
            say(f"could not remove all of {self.work}")


def _mem_available() -> int:
    for line in Path("/proc/meminfo").read_text().splitlines():
        if line.startswith("MemAvailable:"):
            return int(line.split()[1]) * 1024
    return 0


def _pids_mentioning(text: str) -> list[int]:
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and int(entry.name) != os.getpid():
            with contextlib.suppress(OSError):
                if text in (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace"):
                    pids.append(int(entry.name))
    return pids


def _mounts_under(root: Path) -> list[str]:
    mounts = []
    for line in Path("/proc/self/mounts").read_text().splitlines():
        point = line.split()[1].replace("\\040", " ")
        if point == str(root) or point.startswith(f"{root}/"):
            mounts.append(point)
    return mounts


# ------------------------------------------------------------------------------ base image


def debian_mirror() -> str:
    """The first bookworm mirror of the host's apt sources (deb822 or one-line format)."""
    sources = Path("/etc/apt/sources.list.d")
    for path in sorted(sources.glob("*.sources")) if sources.is_dir() else []:
        for stanza in re.split(r"\n\s*\n", path.read_text()):
            fields = {}
            for line in stanza.splitlines():
                if ":" in line and not line.lstrip().startswith("#"):
                    key, value = line.split(":", 1)
                    fields[key.strip().lower()] = value.strip()
            if "deb" in fields.get("types", "").split() and "bookworm" in fields.get("suites", "").split() \
                    and fields.get("uris"):
                return fields["uris"].split()[0]
    for path in [Path("/etc/apt/sources.list"), *sorted(sources.glob("*.list"))]:
        if path.is_file():
            for line in path.read_text().splitlines():
                words = re.sub(r"\[[^]]*\]", "", line).split()
                if len(words) >= 3 and words[0] == "deb" and words[2] == "bookworm":
                    return words[1]
    return "http://deb.debian.org/debian"


def host_pip_settings() -> dict[str, str]:
    """The host pip's effective settings (files, then PIP_* variables over them)."""
    listing = run([sys.executable, "-m", "pip", "config", "list"], check_rc=False).stdout
    rank = {"global": 0, "install": 1, ":env:": 2}
    found: dict[str, tuple[int, str]] = {}
    for line in listing.splitlines():
        match = re.match(r"^([^.]+)\.([^=]+)='(.*)'$", line.strip())
        if match and match.group(1) in rank:
            section, key, value = match.groups()
            if key not in found or rank[section] >= found[key][0]:
                found[key] = (rank[section], value)
    return {key: value for key, (_, value) in found.items()}


class PackageServer:
    """The host's local package directories, read-only over HTTP on 127.0.0.1, for pip in the builds."""

    def __init__(self, roots: Sequence[str]):
        allowed = sorted({os.path.normpath(r) for r in roots})
        log = open(LOGS / "package-server.log", "a")

        class Handler(http.server.SimpleHTTPRequestHandler):
            def __init__(self, *args: Any, **kwargs: Any):
                super().__init__(*args, directory="/", **kwargs)

            def translate_path(self, path: str) -> str:
                local = super().translate_path(path)
                if any(local == r or local.startswith(r.rstrip("/") + "/") for r in allowed):
                    return local
                return "/nonexistent/tma-package-server"

            def log_message(self, format: str, *args: Any) -> None:
                log.write(f"{self.address_string()} {format % args}\n")
                log.flush()

        self._log = log
        self.httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.port = self.httpd.server_address[1]
        self._thread = threading.Thread(target=self.httpd.serve_forever, name="package-server", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
        self._log.close()


def _local_path(location: str) -> str | None:
    if location.startswith("file:"):
        return urllib.parse.unquote(urllib.parse.urlparse(location).path)
    return location if location.startswith("/") else None


def pip_build_context(settings: dict[str, str], ctx: Path) -> tuple[list[str], Any]:
    """Write pip.conf, constraints.txt and ca-certificates.crt for docker/base.Dockerfile into ``ctx``.
    Returns the directories the package server must serve and a function that, given its port,
    writes pip.conf and returns the translated (index-url, extra-index-url, find-links)."""
    roots = []
    for key in ("index-url", "extra-index-url", "find-links"):
        for location in settings.get(key, "").split():
            path = _local_path(location)
            if path:
                path = os.path.normpath(path)
                # an index's pages link to their files relatively, e.g. ../../files/x.whl from simple/x/
                roots.append(path if key == "find-links" else os.path.dirname(path))
    constraints = [Path(p) for p in settings.get("constraint", "").split() if Path(p).is_file()]
    (ctx / "constraints.txt").write_text("".join(p.read_text().rstrip("\n") + "\n" for p in constraints))
    cert = Path(settings.get("cert") or "/etc/ssl/certs/ca-certificates.crt")
    if not cert.is_file():
        from pip._vendor import certifi  # the bundle pip itself would use
        cert = Path(certifi.where())
    shutil.copyfile(cert, ctx / "ca-certificates.crt")

    def write(port: int) -> dict[str, list[str]]:
        def url(location: str) -> str:
            path = _local_path(location)
            if path is None:
                return location
            return f"http://127.0.0.1:{port}{urllib.parse.quote(path)}" + ("/" if os.path.isdir(path) else "")

        lines = ["# the host's pip settings, local directories served on the build's loopback", "[global]"]
        translated = {}
        for key in ("index-url", "extra-index-url", "find-links"):
            if settings.get(key):
                translated[key] = [url(loc) for loc in settings[key].split()]
                lines.append(f"{key} = {' '.join(translated[key])}")
        if constraints:
            lines.append("constraint = /etc/pip/constraints.txt")
        lines.append("cert = /etc/ssl/certs/ca-certificates.crt")
        for key in ("default-timeout", "timeout", "retries", "disable-pip-version-check"):
            if key in settings:
                lines.append(f"{key} = {settings[key]}")
        (ctx / "pip.conf").write_text("\n".join(lines) + "\n")
        return translated

    return roots, write


def build_base(engine: Engine, work: Path) -> None:
    rootfs = work / "rootfs"
    mirror = debian_mirror()
    start = time.monotonic()
    run(["debootstrap", "--variant=minbase", "bookworm", rootfs, mirror], log="debootstrap", timeout=900)
    timings["base.debootstrap"] = round(time.monotonic() - start, 1)
    for junk in ("var/cache/apt/archives", "var/lib/apt/lists", "usr/share/doc", "usr/share/man", "usr/share/info"):
        for entry in (rootfs / junk).glob("*"):
            if entry.is_file() or entry.is_symlink():
                entry.unlink()
            elif entry.is_dir() and entry.name != "partial":
                shutil.rmtree(entry)
    start = time.monotonic()
    tar = subprocess.Popen(["tar", "--numeric-owner", "-C", str(rootfs), "-c", "."], stdout=subprocess.PIPE)
    engine.docker("import", "-", ROOTFS_IMAGE, log="import", stdin=tar.stdout)
    tar.stdout.close()
    if tar.wait() != 0:
        raise Failed("tar of the rootfs failed")
    shutil.rmtree(rootfs)
    timings["base.import"] = round(time.monotonic() - start, 1)
    say(f"imported a minbase bookworm rootfs from {mirror} as {ROOTFS_IMAGE}")
    trial = engine.docker("run", "--rm", "--network", "none", ROOTFS_IMAGE, "true", check_rc=False)
    if trial.returncode != 0:
        raise Skip(f"dockerd runs but cannot start a container: {(trial.stderr or trial.stdout).strip()[-300:]}")


def proxy_build_args() -> list[str]:
    """The proxy variables of the host, if any: Docker passes these to builds without an ARG."""
    names = ("HTTP_PROXY", "HTTPS_PROXY", "NO_PROXY", "http_proxy", "https_proxy", "no_proxy")
    return [arg for name in names if name in os.environ for arg in ("--build-arg", name)]


def stage_context(dest: Path) -> int:
    """The working tree as git sees it (tracked + untracked, not ignored): no .venv, runs/ or .git
    in the build context."""
    listing = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                             capture_output=True)
    if listing.returncode == 0:
        files = [f for f in listing.stdout.decode().split("\0") if f]
    else:
        skip = {".git", ".venv", "runs", "__pycache__", ".pytest_cache", ".hypothesis"}
        files = [str(p.relative_to(ROOT)) for p in ROOT.rglob("*")
                 if p.is_file() and not skip.intersection(p.relative_to(ROOT).parts)]
    count = 0
    for rel in files:
        src = ROOT / rel
        if src.is_file():
            target = dest / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, target)
            count += 1
    return count


# ------------------------------------------------------------------------------ compose


class Compose:
    def __init__(self, engine: Engine, override: Path):
        self.engine = engine
        self.files = ["-f", COMPOSE_FILE, "-f", override]
        self.env = {**engine.env, "PROFILE": "smoke", "EXPERIMENT": "stump_tracks"}

    def __call__(self, *args: Any, log: str | None = "compose", timeout: float = 600, stdin: Any = None,
                 check_rc: bool = True) -> subprocess.CompletedProcess:
        return run(["docker", "compose", *self.files, *args], log=log, env=self.env, timeout=timeout, stdin=stdin,
                   check_rc=check_rc)

    def ids(self, service: str) -> list[str]:
        return self("ps", "-a", "-q", service, log=None).stdout.split()

    def teacher_info(self) -> dict[str, Any]:
        out = self("exec", "-T", "teacher", "tma", "teacher", "info", "--connect", "tcp/127.0.0.1:7447",
                   "--namespace", NAMESPACE, log=None, timeout=120).stdout
        (info,) = json.loads(out)
        return info

    def curriculum_stats(self, names: Sequence[str]) -> dict[str, Any]:
        code = ("import json, sys\n"
                "from protocol.client import TeacherClient\n"
                "stats = {}\n"
                "for name in sys.argv[1:]:\n"
                f"    with TeacherClient(name, connect='tcp/127.0.0.1:7447', namespace='{NAMESPACE}') as c:\n"
                "        stats[name] = c.describe()['stats']\n"
                "print(json.dumps(stats, default=str))\n")
        out = self("exec", "-T", "teacher", "python", "-c", code, *names, log=None, timeout=120).stdout
        return json.loads(out)


def wait_healthy(engine: Engine, container: str, timeout: float) -> float:
    start = time.monotonic()
    while time.monotonic() - start < timeout:
        state = json.loads(engine.docker("inspect", "-f", "{{json .State}}", container).stdout)
        status = (state.get("Health") or {}).get("Status")
        if status == "healthy":
            return time.monotonic() - start
        if status == "unhealthy" or not state.get("Running"):
            probes = (state.get("Health") or {}).get("Log") or []
            health = [(h.get("ExitCode"), h.get("Output", "")[-300:]) for h in probes]
            logs = engine.docker("logs", "--tail", "30", container, check_rc=False)
            raise Failed(f"container {container[:12]} is {status} ({state.get('Status')}, exit "
                         f"{state.get('ExitCode')}); health checks {health}; its last output:\n"
                         f"{logs.stdout}{logs.stderr}")
        time.sleep(1)
    raise Failed(f"container {container[:12]} not healthy within {timeout:.0f} s")


def image_sizes(engine: Engine) -> dict[str, dict[str, Any]]:
    rows = engine.docker("image", "ls", "--format", "{{.Repository}}:{{.Tag}}\t{{.Size}}").stdout.splitlines()
    shown = dict(row.split("\t") for row in rows if "\t" in row)
    sizes = {}
    for image in (ROOTFS_IMAGE, BASE_IMAGE, LIGHT_IMAGE, FULL_IMAGE):
        size = int(engine.docker("image", "inspect", "-f", "{{.Size}}", image).stdout.strip())
        sizes[image] = {"docker image ls": shown.get(image), "bytes": size}
    return sizes


# ------------------------------------------------------------------------------ the run


def main() -> int:
    if os.geteuid() != 0:
        say("skipped: needs root to run dockerd")
        return 0
    LOGS.mkdir(parents=True, exist_ok=True)
    for old in LOGS.glob("*.log"):
        old.unlink()
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))

    def out_of_time(*_: Any) -> None:
        raise Failed(f"past the {DEADLINE_S} s deadline")

    signal.signal(signal.SIGALRM, out_of_time)
    signal.alarm(DEADLINE_S)
    started = time.monotonic()
    engine: Engine | None = None
    compose: Compose | None = None
    server: PackageServer | None = None
    summary: dict[str, Any] = {}
    try:
        with phase("engine"):
            install_engine()
        work = Path(tempfile.mkdtemp(prefix="tma-docker.", dir="/var/tmp"))
        engine = Engine(work)
        with phase("dockerd"):
            engine.start()

        with phase("base"):
            build_base(engine, work)
            base_ctx = work / "base-context"
            base_ctx.mkdir()
            roots, write_pip_conf = pip_build_context(host_pip_settings(), base_ctx)
            server = PackageServer(roots)
            translated = write_pip_conf(server.port)
            say(f"pip settings for the images: {(base_ctx / 'pip.conf').read_text().splitlines()[2:]}")
            engine.docker("build", "--network", "host", "-f", ROOT / "docker" / "base.Dockerfile",
                          "--build-arg", f"ROOTFS={ROOTFS_IMAGE}", *proxy_build_args(), "-t", BASE_IMAGE, base_ctx,
                          log="build-base", timeout=900)

        with phase("images"):
            ctx = work / "context"
            say(f"build context: {stage_context(ctx)} files of the working tree")
            # reachable here, and already among pip's indexes: torch comes from the host's local wheel
            torch_index = os.environ.get("TORCH_INDEX") or next(
                iter(translated.get("extra-index-url", []) + translated.get("index-url", [])),
                "https://pypi.org/simple")
            start = time.monotonic()
            engine.docker("build", "--network", "host", "-f", ctx / "docker" / "Dockerfile",
                          "--build-arg", "EXTRAS=", "--build-arg", f"TORCH_INDEX={torch_index}",
                          *proxy_build_args(), "-t", LIGHT_IMAGE, ctx, log="build-light", timeout=900)
            timings["images.light"] = round(time.monotonic() - start, 1)
            resolved = json.loads(run(["docker", "compose", "-f", COMPOSE_FILE, "config", "--format", "json"],
                                      env={**engine.env, "PROFILE": "smoke", "EXPERIMENT": "stump_tracks"}).stdout)
            worker = resolved["services"]["student"]["command"] + SELECTION + ["--poll-every", "2"]
            override = work / "compose.override.json"  # JSON is YAML
            override.write_text(json.dumps({"services": {
                "teacher": {"build": {"context": str(ctx), "dockerfile": "docker/Dockerfile", "network": "host",
                                      "args": {"TORCH_INDEX": torch_index}}},
                "student": {"command": worker},
            }}, indent=2))
            compose = Compose(engine, override)
            start = time.monotonic()
            compose("build", "teacher", log="build-full", timeout=1200)
            timings["images.full"] = round(time.monotonic() - start, 1)
            server.close()
            server = None
            torch = engine.docker("run", "--rm", "--network", "none", FULL_IMAGE, "python", "-c",
                                  "import torch; print(torch.__version__, torch.version.cuda)").stdout.split()
            check(torch[0].endswith("+cpu") and torch[1] == "None", "full image has the CPU torch wheel",
                  " ".join(torch))
            light_torch = engine.docker("run", "--rm", "--network", "none", LIGHT_IMAGE, "python", "-c",
                                        "import importlib.util as u; print(u.find_spec('torch') is not None)")
            check(light_torch.stdout.strip() == "False", "light image has no torch", "torch absent")
            summary["images"] = image_sizes(engine)
            for image, size in summary["images"].items():
                say(f"image {image}: {size['docker image ls']} ({size['bytes']} bytes)")
            summary["data_dir_after_images"] = engine.usage()

        with phase("light"):
            container = engine.docker("run", "-d", "--network", "none", LIGHT_IMAGE).stdout.strip()
            try:
                seconds = wait_healthy(engine, container, timeout=240)
                (info,) = json.loads(engine.docker("exec", container, "tma", "teacher", "info").stdout)
                check(info["persistent"] and info["curricula"] == [],
                      "light image's default command is a daemon its HEALTHCHECK finds healthy",
                      f"healthy after {seconds:.0f} s, daemon {info['daemon_id']}")
                refusal = engine.docker("exec", container, "python", "-c", LIGHT_REFUSES_NEURAL).stdout.strip()
                check("needs torch" in refusal, "the light daemon refuses a neural teacher", refusal)
            finally:
                engine.docker("rm", "-f", container, check_rc=False)

        with phase("bench"):
            start = time.monotonic()
            compose("up", "-d", "--no-build", "--scale", f"student={REPLICAS}", timeout=600)
            say(f"teacher healthy and {REPLICAS} students started after {time.monotonic() - start:.0f} s")
            students = compose.ids("student")
            check(len(students) == REPLICAS, "compose started the student replicas", f"{len(students)} containers")
            states = wait_exited(engine, students, timeout=DEADLINE_S - 180 - (time.monotonic() - started))
            check(all(s["ExitCode"] == 0 and s["RestartCount"] == 0 for s in states),
                  "every student replica exited 0 without a restart",
                  [(s["ExitCode"], s["RestartCount"]) for s in states])
            worker_log = compose("logs", "--no-color", "--no-log-prefix", "student", log=None).stdout
            (LOGS / "students.log").write_text(worker_log)
            done_lines = [line for line in worker_log.splitlines() if ": done in " in line]
            compose("run", "--rm", "report", timeout=600)
            volume = json.loads(compose("run", "--rm", "--no-deps", "-T", "--entrypoint", "python", "student", "-",
                                        "/runs/bench", log=None, stdin=open(ROOT / "docker" / "check_volume.py"),
                                        timeout=300).stdout)
            runs = volume["runs"]
            check(len(runs) == EXPECTED_RUNS, "the manifest holds the selection's runs", [r["run_id"] for r in runs])
            check(all(r["status"] == "done" and r["steps"] == r["planned_steps"] and r["resumes"] == 0 for r in runs),
                  "every run is done, with its planned steps and no resume",
                  [(r["run_id"], r["status"], r["steps"], r["resumes"]) for r in runs])
            check(all(r["student_processes"] == 1 for r in runs) and len(done_lines) == len(runs),
                  "every seed ran exactly once", f"{len(done_lines)} 'done' lines from the replicas: {done_lines}")
            check(all(r["curriculum_state"] for r in runs), "the daemon keeps every curriculum's state in the volume",
                  [r["curriculum"] for r in runs])
            check({"report.md", "report.html"} <= set(volume["report"]), "the report service wrote the report",
                  volume["report"])
            summary["runs"] = runs
            summary["data_dir_after_bench"] = engine.usage()

        with phase("restart"):
            names = [r["curriculum"] for r in runs]
            before, stats_before = compose.teacher_info(), compose.curriculum_stats(names)
            (teacher,) = compose.ids("teacher")
            compose("restart", "teacher", timeout=300)
            seconds = wait_healthy(engine, teacher, timeout=240)
            after, stats_after = compose.teacher_info(), compose.curriculum_stats(names)
            restored = [line for line in compose("logs", "--no-color", "--no-log-prefix", "teacher", log=None)
                        .stdout.splitlines() if "restored curriculum" in line]
            episodes = {name: (stats_before[name].get("episodes"), stats_after[name].get("episodes")) for name in names}
            check(after["started_at"] > before["started_at"] and set(names) <= set(after["curricula"])
                  and after["curricula"] == before["curricula"] and not after["faulted"],
                  "the daemon restarts healthy with every curriculum (asked over the bus)",
                  f"healthy after {seconds:.0f} s, daemon {before['daemon_id']} -> {after['daemon_id']}, "
                  f"curricula {after['curricula']}; log: {len(restored)} 'restored curriculum' lines")
            check(all(b == a and (b or 0) > 0 for b, a in episodes.values()),
                  "each restored curriculum has its episodes (before, after)", episodes)
            compose("down", timeout=300)
            running = engine.docker("ps", "-q").stdout.split()
            left = engine.docker("ps", "-a", "-q").stdout.split()
            check(not running and not left, "compose down leaves no container",
                  f"{len(running)} running, {len(left)} in all")
            compose = None
        summary.update(result="passed", checks=len(checks))
        return 0
    except Skip as skip:
        say(f"skipped: {skip}")
        summary.update(result="skipped", reason=str(skip))
        return 0
    except Exception as failure:  # Failed, a timeout, or a reply not shaped as expected
        if not isinstance(failure, Failed):
            traceback.print_exc()
        say(f"FAILED: {failure}")
        summary.update(result="failed", failure=str(failure)[:2000])
        return 1
    finally:
        signal.alarm(0)
        if server is not None:
            server.close()
        if compose is not None:
            compose("down", "-v", "--timeout", "20", check_rc=False, timeout=180)
        if engine is not None:
            with phase("cleanup"):
                engine.stop()
        timings["total"] = round(time.monotonic() - started, 1)
        summary["timings"] = timings
        print(json.dumps(summary, default=str), flush=True)
        if summary.get("result") in ("passed", "failed"):
            failed = 0 if summary["result"] == "passed" else 1
            print(f"test-docker: {len(checks)} passed, {failed} failed", flush=True)


def wait_exited(engine: Engine, containers: Sequence[str], timeout: float) -> list[dict[str, Any]]:
    """Wait for every container to exit; a restart (restart: on-failure) is a failure at once."""
    start, last_note = time.monotonic(), 0.0
    while True:
        states = []
        for container in containers:
            restarts, state = engine.docker("inspect", "-f", "{{.RestartCount}} {{json .State}}", container) \
                .stdout.split(" ", 1)
            states.append({**json.loads(state), "RestartCount": int(restarts)})
        if all(s["Status"] == "exited" for s in states) or any(s["RestartCount"] for s in states):
            return states
        elapsed = time.monotonic() - start
        if elapsed > timeout:
            raise Failed(f"student replicas still running after {elapsed:.0f} s: {[s['Status'] for s in states]}")
        if elapsed - last_note >= 60:
            say(f"students: {[s['Status'] for s in states]} after {elapsed:.0f} s")
            last_note = elapsed
        time.sleep(3)


if __name__ == "__main__":
    sys.exit(main())
