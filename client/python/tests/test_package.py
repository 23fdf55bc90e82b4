"""`pip install ./client/python` works offline and generates the stubs."""

import os
import shutil
import subprocess
import sys

from conftest import REPO


def test_pip_installs_the_package_offline_into_a_venv(work_dir):
    venv = os.path.join(work_dir, "venv")
    # Debian's grpcio, protobuf and numpy come from the system site packages.
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", "--without-pip",
                    venv], check=True)
    source = os.path.join(work_dir, "client_python")  # pip builds in place: a copy
    shutil.copytree(os.path.join(REPO, "client", "python"), source,
                    ignore=shutil.ignore_patterns("build", "*.egg-info", "_proto", "__pycache__"))
    env = dict(os.environ, VO_PROTO_DIR=os.path.join(REPO, "proto"), PIP_ROOT_USER_ACTION="ignore",
               PYTHONPATH="")
    python = os.path.join(venv, "bin", "python")
    install = subprocess.run([python, "-m", "pip", "install", "--no-index",
                              "--disable-pip-version-check", source], env=env,
                             capture_output=True, text=True)
    assert install.returncode == 0, install.stdout + install.stderr
    check = subprocess.run([python, "-c", "import stereo_vo, sys; "
                            "print(stereo_vo.__file__); print(stereo_vo.pb.Frame.DESCRIPTOR.file.name)"],
                           env=env, cwd=work_dir, capture_output=True, text=True)
    assert check.returncode == 0, check.stderr
    path, proto = check.stdout.split()
    assert path.startswith(os.path.join(venv, "lib")), path
    assert proto == "vo/v1/visual_odometry.proto"


def test_the_stubs_are_not_committed():
    files = subprocess.run(["git", "ls-files", "client/python"], cwd=REPO, capture_output=True,
                           text=True).stdout.split()
    if not files:  # not a git checkout
        return
    assert "client/python/setup.py" in files
    assert not [f for f in files if f.endswith(("_pb2.py", "_pb2_grpc.py"))]
