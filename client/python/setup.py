"""Build and install the stereo_vo Python client.

    pip install ./client/python                      # in a venv (Debian: python3 -m venv
                                                     #   --system-site-packages)
    pip install --no-deps --target DIR ./client/python

Offline on purpose: there is no pyproject.toml, so pip builds with the
setuptools and wheel already installed (Debian's python3-setuptools,
python3-wheel) instead of fetching them into an isolated environment. The gRPC
stubs are generated here, at build time, from proto/vo/v1/visual_odometry.proto
with protoc and grpc_python_plugin (Debian: protobuf-compiler,
protobuf-compiler-grpc); they are never committed. Environment overrides:
VO_PROTO_DIR (the folder holding vo/v1/visual_odometry.proto), PROTOC,
GRPC_PYTHON_PLUGIN.
"""

import os
import shutil
import subprocess

from setuptools import setup
from setuptools.command.build_py import build_py

HERE = os.path.dirname(os.path.abspath(__file__))
PROTO_NAME = os.path.join("vo", "v1", "visual_odometry.proto")


def find_tool(env, name):
    path = os.environ.get(env) or shutil.which(name)
    if not path or not os.path.exists(path):
        raise SystemExit(f"stereo_vo: {name} not found (set {env}; Debian: apt-get install "
                         "protobuf-compiler protobuf-compiler-grpc)")
    return path


def generate_stubs(out_dir):
    """Writes stereo_vo/_proto/visual_odometry_pb2{,_grpc}.py under out_dir."""
    proto_dir = os.environ.get("VO_PROTO_DIR") or os.path.join(HERE, "..", "..", "proto")
    if not os.path.exists(os.path.join(proto_dir, PROTO_NAME)):
        raise SystemExit(f"stereo_vo: {PROTO_NAME} not found under {proto_dir} (set VO_PROTO_DIR)")
    gen = os.path.join(out_dir, "stereo_vo", "_proto")
    tmp = gen + ".tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    os.makedirs(tmp)
    subprocess.run([find_tool("PROTOC", "protoc"), "-I" + proto_dir, "--python_out=" + tmp,
                    "--grpc_python_out=" + tmp,
                    "--plugin=protoc-gen-grpc_python=" + find_tool("GRPC_PYTHON_PLUGIN",
                                                                   "grpc_python_plugin"),
                    os.path.join(proto_dir, PROTO_NAME)], check=True)
    # The proto keeps its own file name (vo/v1/visual_odometry.proto) in the
    # descriptor pool; only the Python modules move into the package, so the
    # gRPC module's absolute `from vo.v1 import` becomes a relative one.
    src = os.path.join(tmp, "vo", "v1")
    shutil.rmtree(gen, ignore_errors=True)
    os.makedirs(gen)
    with open(os.path.join(src, "visual_odometry_pb2_grpc.py")) as f:
        grpc_code = f.read().replace("from vo.v1 import visual_odometry_pb2",
                                     "from . import visual_odometry_pb2")
    with open(os.path.join(gen, "visual_odometry_pb2_grpc.py"), "w") as f:
        f.write(grpc_code)
    shutil.copy(os.path.join(src, "visual_odometry_pb2.py"), gen)
    with open(os.path.join(gen, "__init__.py"), "w") as f:
        f.write('"""Generated from proto/vo/v1/visual_odometry.proto at build time."""\n')
    shutil.rmtree(tmp)


class BuildPyWithStubs(build_py):
    def run(self):
        super().run()
        generate_stubs(self.build_lib)


setup(
    name="stereo_vo",
    version="0.1.0",
    description="Python client of the stereo-vo visual odometry gRPC service (vo.v1)",
    packages=["stereo_vo"],
    package_data={"stereo_vo": ["py.typed"]},
    python_requires=">=3.9",
    # Debian's python3-grpcio, python3-protobuf and python3-numpy provide
    # these; they are not fetched from any index.
    install_requires=["grpcio", "protobuf", "numpy"],
    cmdclass={"build_py": BuildPyWithStubs},
)
