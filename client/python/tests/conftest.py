"""Fixtures of the stereo_vo tests: a real vo_server on 127.0.0.1 with an
ephemeral port, the in-process reference run, a TCP proxy that can cut the
link, and test certificates made with the openssl CLI.

Binaries: VO_SERVER_BINARY and VO_CLIENT_BINARY (CTest sets them), else
build/bin/ of this checkout. The stereo_vo package is imported from
PYTHONPATH (CTest points it at the build's `pip install --target` folder).
"""

import os
import selectors
import shutil
import signal
import socket
import subprocess
import threading
import time

import pytest

if not os.environ.get("CI"):
    for module in ("grpc", "google.protobuf", "numpy"):
        pytest.importorskip(module, reason=f"{module} is missing (apt-get install python3-grpcio "
                            "python3-protobuf python3-numpy)")

import stereo_vo  # noqa: E402

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))
SEQUENCE = os.path.join(REPO, "tests", "data", "kitti00_sample")


def binary(env, name):
    path = os.environ.get(env) or os.path.join(REPO, "build", "bin", name)
    if not os.path.exists(path):
        pytest.fail(f"{path} does not exist (build it, or set {env})")
    return path


class Server:
    """vo_server on 127.0.0.1:<ephemeral>; stop() sends SIGTERM and checks exit 0."""

    def __init__(self, work_dir, flags=()):
        os.makedirs(work_dir, exist_ok=True)
        self.work_dir = work_dir
        port_file = os.path.join(work_dir, "port")
        if os.path.exists(port_file):
            os.remove(port_file)
        self.log_path = os.path.join(work_dir, "server.log")
        self._log = open(self.log_path, "w")
        self.process = subprocess.Popen(
            [binary("VO_SERVER_BINARY", "vo_server"), "--listen=127.0.0.1:0",
             "--port_file=" + port_file, *flags], stdout=self._log, stderr=subprocess.STDOUT)
        self.port = 0
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and self.process.poll() is None:
            if os.path.exists(port_file):
                text = open(port_file).read().strip()
                if text.isdigit():
                    self.port = int(text)
                    break
            time.sleep(0.02)
        if not self.port:
            self.stop(check=False)
            pytest.fail("vo_server did not start:\n" + self.log())
        self.address = f"127.0.0.1:{self.port}"

    def log(self):
        with open(self.log_path) as f:
            return f.read()

    def stop(self, check=True):
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                code = self.process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.process.kill()
                code = self.process.wait()
            if check:
                assert code == 0, f"vo_server exited with {code} after SIGTERM:\n{self.log()}"
        self._log.close()


@pytest.fixture
def work_dir(tmp_path):
    return str(tmp_path)


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    s = Server(str(tmp_path_factory.mktemp("server")))
    yield s
    s.stop()


@pytest.fixture(scope="module")
def client(server):
    with stereo_vo.Client(server.address) as c:
        c.wait_ready()
        yield c


@pytest.fixture(scope="session")
def sequence():
    return stereo_vo.KittiSequence(SEQUENCE)


def read_kitti(path):
    with open(path) as f:
        return [[float(v) for v in line.split()] for line in f if line.strip()]


@pytest.fixture(scope="session")
def reference_run(tmp_path_factory):
    """`vo_client run` on the bundled clip: (KITTI text, rows of 12 numbers)."""
    out = str(tmp_path_factory.mktemp("run") / "run.txt")
    subprocess.run([binary("VO_CLIENT_BINARY", "vo_client"), "run", "--sequence=" + SEQUENCE,
                    "--output=" + out], check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.PIPE)
    with open(out) as f:
        text = f.read()
    return text, read_kitti(out)


def assert_poses_match_run(poses, rows):
    """Every pose equals vo_client run's to 1e-9 (relative for |v| > 1: the
    file prints 10 significant digits, so it is exact to 5e-10 of |v|), and
    printed the same way the file is byte for byte."""
    assert len(poses) == len(rows) == 30
    for i, (pose, row) in enumerate(zip(poses, rows)):
        assert pose.ok, f"frame {i}: {pose.error}"
        assert pose.frame_index == i
        got = pose.world_from_cam[:3, :].ravel()
        for g, w in zip(got, row):
            assert abs(g - w) <= 1e-9 * max(1.0, abs(w)), f"frame {i}: {g!r} != run's {w!r}"
    # The clip drives about 0.8 m per frame forward (z): real motion, so two
    # empty or equally wrong trajectories cannot pass.
    assert 20.0 < rows[-1][11] < 30.0


class CuttingProxy:
    """Forwards 127.0.0.1:<port> to a target port. hold() stops passing the
    server's bytes to the client (answers are lost as on a dead link);
    cut() severs every open connection on both sides. New connections work."""

    def __init__(self, target_port):
        self.target_port = target_port
        self.lock = threading.Lock()
        self.pairs = []
        self.accepted = 0
        self.holding = False
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.listener.bind(("127.0.0.1", 0))
        self.listener.listen(16)
        self.port = self.listener.getsockname()[1]
        self.address = f"127.0.0.1:{self.port}"
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self):
        while True:
            try:
                downstream, _ = self.listener.accept()
            except OSError:
                return
            try:
                upstream = socket.create_connection(("127.0.0.1", self.target_port))
            except OSError:
                downstream.close()
                continue
            pair = (downstream, upstream)
            with self.lock:
                self.pairs.append(pair)
                self.accepted += 1
            threading.Thread(target=self._pump, args=(pair,), daemon=True).start()

    def _pump(self, pair):
        downstream, upstream = pair
        sel = selectors.DefaultSelector()
        sel.register(downstream, selectors.EVENT_READ)
        sel.register(upstream, selectors.EVENT_READ)
        try:
            while True:
                for key, _ in sel.select():
                    data = key.fileobj.recv(1 << 16)
                    if not data:
                        return
                    if key.fileobj is downstream:
                        upstream.sendall(data)
                    elif not self.holding:
                        downstream.sendall(data)
        except (OSError, ValueError):
            return
        finally:
            sel.close()
            self._close(pair)

    def _close(self, pair):
        with self.lock:
            if pair in self.pairs:
                self.pairs.remove(pair)
        for s in pair:
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            s.close()

    def hold(self):
        self.holding = True

    def cut(self):
        with self.lock:
            pairs = list(self.pairs)
        self.holding = False
        for pair in pairs:
            self._close(pair)
        return len(pairs)

    def close(self):
        self.listener.close()
        self.cut()


def make_pki(folder):
    """A CA and a server certificate for 127.0.0.1 signed by it, plus an
    unrelated CA; made now with the openssl CLI (no key is committed)."""
    openssl = shutil.which("openssl")
    if openssl is None:
        pytest.skip("no openssl command")

    def run(*args):
        subprocess.run([openssl, *args], cwd=folder, check=True, capture_output=True)

    key = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
    for ca in ("ca", "other_ca"):
        run("req", "-x509", *key, "-keyout", ca + ".key", "-out", ca + ".pem", "-days", "1",
            "-subj", "/CN=" + ca, "-addext", "basicConstraints=critical,CA:TRUE",
            "-addext", "keyUsage=critical,keyCertSign,cRLSign")
    run("req", *key, "-keyout", "server.key", "-out", "server.csr", "-subj", "/CN=server")
    with open(os.path.join(folder, "server.ext"), "w") as f:
        f.write("subjectAltName=IP:127.0.0.1,DNS:localhost\nextendedKeyUsage=serverAuth\n")
    run("x509", "-req", "-in", "server.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-set_serial",
        "1", "-days", "1", "-out", "server.pem", "-extfile", "server.ext")
    return {name: os.path.join(folder, name + ".pem") for name in ("ca", "other_ca", "server")} | {
        "server_key": os.path.join(folder, "server.key")}

