"""Security by default (design decision 7) and what a peer can and cannot make the emulator do.

* The emulator binds loopback unless told otherwise: the in-process server, the Emulator, the CLI
  default and a daemon subprocess (its listening socket as the kernel reports it).
* Allow-lists: the Emulator's ``allowed_peers`` with single hosts against networks, tried from two
  real source addresses (Linux routes all of 127/8 to loopback, so a client can dial from
  127.0.0.2); the client's listen role (``LibIiwa(..., allowed_peers=...)``) skipping a cabinet
  that is not on the list and accepting the emulator that is.
* Nothing a peer sends makes the daemon touch files or run code: fuzz traffic against a daemon
  started in an empty working directory with HOME pointed at another empty directory leaves both
  empty, and the daemon holds no file open afterwards that it did not hold at start-up. A source
  scan makes sure no eval/exec/pickle/subprocess/os.system/open() exists in the emulator or client
  at all, apart from an explicit allow-list of start-up model loading.
"""

from __future__ import annotations

import ast
import os
import pathlib
import socket
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np
import pytest

from cabinet_emulator.cabinet import Cabinet
from cabinet_emulator.cli import parser
from cabinet_emulator.emulator import Emulator
from cabinet_emulator.server import CabinetServer
from libiiwa import LibIiwa
from libiiwa.protocol import Codec, Error
from test_daemon import READY, listeners_on
from test_fuzz import FrameGenerator, FuzzPeer, check_states
from wire_peer import free_port

pytestmark = [pytest.mark.timeout(60), pytest.mark.filterwarnings("ignore::RuntimeWarning")]

ROOT = pathlib.Path(__file__).resolve().parent.parent
HOST = "127.0.0.1"
OTHER = "127.0.0.2"        # another loopback source address


def _can_use(address: str) -> bool:
    with socket.socket() as probe:
        try:
            probe.bind((address, 0))
            return True
        except OSError:
            return False


needs_second_loopback = pytest.mark.skipif(not _can_use(OTHER), reason=f"cannot bind {OTHER} here")


# -- loopback by default --------------------------------------------------------------------------

def test_the_server_and_the_emulator_bind_loopback_by_default():
    cabinet = Cabinet()
    try:
        server = CabinetServer(cabinet, Codec(), port=0)
        assert server.host == HOST
        server.bind()
        assert server._listener.getsockname()[0] == HOST
        server.stop()
    finally:
        cabinet.close()
    with Emulator() as emulator:
        assert emulator.address[0] == HOST
        assert emulator.server._listener.getsockname()[0] == HOST
        if os.path.exists("/proc/net/tcp"):
            assert listeners_on(emulator.address[1]) == [HOST]
    assert parser().parse_args([]).host == HOST


# -- the emulator's allow-list ----------------------------------------------------------------------

def _served(address, source: str) -> bool:
    """Does the emulator answer a poll from ``source``? (A refused peer is closed at once.)"""
    with socket.create_connection(address, timeout=5.0, source_address=(source, 0)) as sock:
        codec = Codec()
        try:
            sock.sendall(codec.encode_command(np.zeros(8)))
            reply = b""
            while len(reply) < codec.state_size:
                piece = sock.recv(codec.state_size - len(reply))
                if not piece:
                    return False
                reply += piece
        except ConnectionError:
            return False
    return bool(codec.decode_state(reply)[34] == Error.NO_ERROR)


@needs_second_loopback
@pytest.mark.parametrize("allowed, from_first, from_other", [
    (["127.0.0.1"], True, False),                  # a single host is that host only
    (["127.0.0.1/32"], True, False),
    (["127.0.0.2"], False, True),
    (["127.0.0.0/30"], True, True),                # a network: every host in it
    (["127.0.0.2/31"], False, True),               # .2 and .3, not .1
    (["127.0.0.0/8"], True, True),
    (["10.0.0.0/8", "127.0.0.2"], False, True),    # lists are OR-combined
    (["10.0.0.0/8", "192.168.0.0/16"], False, False),
    (["::1"], False, False),                       # an IPv6 entry never matches an IPv4 peer
    (["0.0.0.0/0"], True, True),
])
def test_emulator_allow_list_hosts_and_networks(allowed, from_first, from_other):
    with Emulator(allowed_peers=allowed) as emulator:
        assert _served(emulator.address, HOST) is from_first
        # The next peer is served once the previous session ended (or was never opened).
        deadline = time.monotonic() + 5.0
        while emulator.server._peer is not None and time.monotonic() < deadline:
            time.sleep(0.005)
        assert _served(emulator.address, OTHER) is from_other
        assert emulator.server.sessions == int(from_first) + int(from_other)


def test_emulator_without_allow_list_serves_any_peer():
    with Emulator() as emulator:
        assert _served(emulator.address, HOST)


# -- the client's listen role: an allow-list of cabinets ------------------------------------------

@needs_second_loopback
def test_listening_client_skips_a_cabinet_off_its_list_and_takes_the_emulator():
    port = free_port()
    outcome = {}

    def listen():
        try:
            outcome["client"] = LibIiwa(HOST, port, allowed_peers=[HOST], accept_timeout=20.0, timeout=10.0)
        except Exception as error:   # reported below
            outcome["error"] = error

    thread = threading.Thread(target=listen, daemon=True)
    thread.start()
    impostor = None
    deadline = time.monotonic() + 10.0
    while impostor is None:
        try:
            impostor = socket.create_connection((HOST, port), timeout=1.0, source_address=(OTHER, 0))
        except OSError:
            assert time.monotonic() < deadline, "the client never listened"
            time.sleep(0.02)
    with impostor:
        impostor.settimeout(5.0)
        assert impostor.recv(1) == b""       # closed without a command: no frame reached it
    assert thread.is_alive()                 # still waiting for the real cabinet
    with Emulator(connect=(HOST, port)) as emulator:
        thread.join(20.0)
        assert "client" in outcome, outcome
        with outcome["client"] as iiwa:
            state = iiwa.state()
            assert state.last_error == Error.NO_ERROR and state.is_ready_to_move
        assert emulator.server.sessions >= 1


# -- no files, no code ----------------------------------------------------------------------------

def _open_files(pid: int) -> set:
    """Targets of the process's file descriptors that are files (not sockets, pipes, epoll, …)."""
    found = set()
    fd_dir = f"/proc/{pid}/fd"
    for fd in os.listdir(fd_dir):
        try:
            target = os.readlink(os.path.join(fd_dir, fd))
        except OSError:
            continue   # closed meanwhile
        if target.startswith(("socket:", "pipe:", "anon_inode:")):
            continue
        found.add(target)
    return found


def _files_under(path: str) -> list:
    return [os.path.join(d, f) for d, dirs, files in os.walk(path) for f in files + dirs]


@pytest.mark.skipif(not os.path.isdir("/proc/self/fd"), reason="needs /proc")
def test_fuzzing_a_daemon_writes_no_files_and_opens_none():
    with tempfile.TemporaryDirectory() as work, tempfile.TemporaryDirectory() as home, \
            tempfile.TemporaryFile(mode="w+") as log:
        env = dict(os.environ, HOME=home, PYTHONDONTWRITEBYTECODE="1", PYTHONPATH=str(ROOT))
        process = subprocess.Popen([sys.executable, "-m", "cabinet_emulator", "--port", "0", "--clock", "fast"],
                                   cwd=work, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                   stderr=log, text=True)
        try:
            port = None
            deadline = time.monotonic() + 20.0
            while port is None:
                assert time.monotonic() < deadline, "no ready line"
                line = process.stdout.readline()
                assert line, f"the daemon exited ({process.poll()}) before it was ready"
                match = READY.search(line)
                if match:
                    port = int(match.group(3))
            assert listeners_on(port) == [HOST]          # the daemon too binds loopback only
            # One session first, so everything a session needs (lazy imports) is loaded.
            with LibIiwa.connect(HOST, port, timeout=10.0) as iiwa:
                iiwa.state()
            time.sleep(0.2)
            before = _open_files(process.pid)

            answered = 0
            rng = np.random.default_rng(11)
            for session in range(3):
                peer = FuzzPeer((HOST, port))
                generator = FrameGenerator(seed=500 + session)
                for _ in range(20):
                    states = peer.exchange(generator.frames(25))
                    check_states(states, -np.full(7, 3.06), np.full(7, 3.06), np.full(7, 2.41), "daemon")
                    answered += len(states)
                    peer.send_bytes(rng.bytes(int(rng.integers(1, 400))))   # garbage, misaligning
                    answered += len(peer.read_due())
                peer.close()
                time.sleep(0.05)
            assert answered >= 1500
            time.sleep(0.2)
            assert process.poll() is None, "the daemon died"
            with LibIiwa.connect(HOST, port, timeout=10.0, connect_timeout=10.0) as iiwa:
                assert iiwa.state().last_error == Error.NO_ERROR

            after = _open_files(process.pid)
            assert after <= before, f"files the daemon opened while serving: {sorted(after - before)}"
            assert _files_under(work) == [], f"files in the working directory: {_files_under(work)}"
            assert _files_under(home) == [], f"files in HOME: {_files_under(home)}"
        finally:
            if process.poll() is None:
                process.terminate()
                try:
                    process.wait(10.0)
                except subprocess.TimeoutExpired:
                    process.kill()
                    process.wait(5.0)
            process.stdout.close()


# Names whose use would let data reach code execution, serialization or the file system.
DANGEROUS_CALLS = {"eval", "exec", "compile", "__import__", "open", "input", "breakpoint"}
DANGEROUS_ATTRIBUTES = {
    "system", "popen", "execv", "execve", "execl", "execlp", "execvp", "spawnl", "spawnv", "fork",
    "loads", "load", "dump", "dumps", "import_module", "run_path", "run_module",
    "from_file", "from_xml", "buildModelFromUrdf", "loadtxt", "savetxt", "save", "savez", "fromfile",
    "tofile", "read_text", "write_text", "read_bytes", "write_bytes", "unlink", "remove", "rmtree",
    "mkdir", "makedirs", "rename", "replace_file", "chmod", "open",
}
DANGEROUS_MODULES = {"pickle", "cPickle", "dill", "marshal", "shelve", "subprocess", "ctypes", "importlib",
                     "runpy", "yaml", "code", "codeop", "pty", "shutil", "tempfile"}
# Legitimate uses: loading the robot description shipped with the package, at start-up, from a
# path made of the package directory and a robot name the CLI restricts to its choices.
# And where numba caches the compiled tick (cabinet_emulator/jit.py): the temporary folder's name,
# asked once at import when the package and home are read-only, from no input a peer gives.
# And MuJoCo's own C library, the one its Python package ships and has loaded, from that package's
# directory, for the compiled control loop (cabinet_emulator/native.py): its mj_step and views of
# the MjData structs the bindings allocated, at offsets checked against the bindings before use.
ALLOWED = {
    ("cabinet_emulator/native.py", "import ctypes"),
    ("cabinet_emulator/model/__init__.py", "buildModelFromUrdf"),
    ("cabinet_emulator/world.py", "from_file"),
    ("cabinet_emulator/jit.py", "import tempfile"),
}
# Batch tooling shipped in the package that the daemon never imports (checked below): it runs the
# caller's own code on purpose (tasks pickled for a cluster, the caller's sources sent to its
# workers), and no peer of an emulator can reach it.
NOT_IN_THE_DAEMON = {"cabinet_emulator/executor.py", "cabinet_emulator/cluster.py"}


def _uses(path: pathlib.Path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            func = node.func
            if isinstance(func, ast.Name) and func.id in DANGEROUS_CALLS:
                yield func.id, node.lineno
            elif isinstance(func, ast.Attribute) and func.attr in DANGEROUS_ATTRIBUTES:
                # np.save-like names on our own objects are fine only if they are not I/O:
                # none exist today, so every hit is reported.
                yield func.attr, node.lineno
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] in DANGEROUS_MODULES:
                    yield f"import {alias.name}", node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.module and node.module.split(".")[0] in DANGEROUS_MODULES:
                yield f"from {node.module} import", node.lineno


def test_no_eval_exec_pickle_subprocess_or_file_access_in_the_sources():
    sources = sorted((ROOT / "cabinet_emulator").rglob("*.py")) + sorted((ROOT / "libiiwa").rglob("*.py"))
    assert len(sources) > 20
    found, allowed_seen = [], set()
    for path in sources:
        relative = path.relative_to(ROOT).as_posix()
        if relative in NOT_IN_THE_DAEMON:
            continue
        for name, line in _uses(path):
            if (relative, name) in ALLOWED:
                allowed_seen.add((relative, name))
            else:
                found.append(f"{relative}:{line}: {name}")
    assert not found, "calls that could run code or touch files:\n" + "\n".join(found)
    assert allowed_seen == ALLOWED, f"allow-list entries no longer needed: {ALLOWED - allowed_seen}"


def test_the_daemon_and_the_emulator_never_load_the_batch_tooling():
    modules = sorted(p.replace("/", ".")[:-3] for p in NOT_IN_THE_DAEMON)
    code = ("import sys\nfrom cabinet_emulator.cli import main\nfrom cabinet_emulator import Emulator\n"
            "with Emulator(scene='slot') as emulator:\n    emulator.client().state()\n    emulator.advance(0.01)\n"
            f"print(sorted(set({modules!r}) & set(sys.modules)))\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"
    assert all((ROOT / p).exists() for p in NOT_IN_THE_DAEMON)


def test_the_allow_listed_model_loading_takes_no_peer_data():
    """The two allowed loads happen in constructors, from the package's own directory; the robot
    name that picks the file can only be one of the CLI's choices."""
    robot = next(a for a in parser()._actions if a.dest == "robot")
    assert set(robot.choices) == {"iiwa14", "iiwa7"}
    text = (ROOT / "cabinet_emulator/model/__init__.py").read_text()
    assert 'self.urdf_path = _HERE / f"{robot}.urdf"' in text
    # No command handler reaches a constructor of the model or the world.
    cabinet_source = (ROOT / "cabinet_emulator/cabinet.py").read_text()
    handlers = cabinet_source[cabinet_source.index("def handle("):]
    assert "RobotModel(" not in handlers and "World(" not in handlers


def test_the_source_scan_would_catch_each_kind_of_use(tmp_path):
    sample = tmp_path / "sample.py"
    sample.write_text(
        "import pickle\nfrom subprocess import run\nimport os\n"
        "eval('1')\nexec('x = 1')\nopen('f')\nos.system('true')\npickle.loads(b'')\n")
    names = {name for name, _line in _uses(sample)}
    assert {"import pickle", "from subprocess import", "eval", "exec", "open", "system", "loads"} <= names
