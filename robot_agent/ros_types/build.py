"""Generate and compile real ROS 2 typesupport for the message packages kept beside this file
(``duckietown_msgs``), and install it next to ``std_msgs`` in the ROS installation that rclpy
comes from (the pip wheels' environment, or /opt/ros/<distro>).

It runs the rosidl generators that ship with rclpy (rosidl_adapter, type_description, C,
Fast DDS C, introspection C, the C dispatch and Python), then a C/C++ compiler, as colcon would:
the type names and RIHS01 hashes are rosidl's own, so the bridge interoperates with nodes built
from the same definitions. Libraries go where std_msgs' libraries are, which is on the
library path of every process that can import rclpy (the pip wheels put ``<prefix>/lib`` there).

    python -m robot_agent.ros_types.build            # build what is missing or out of date
    python -m robot_agent.ros_types.build --check    # exit 1 if something needs building
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import importlib.util
import io
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
PACKAGES = ("duckietown_msgs",)
DEPENDENCIES = ("std_msgs", "builtin_interfaces")  # what the definitions use
STAMP = "BUILT_FROM"  # in the installed Python package: the hash of the definitions built


class BuildError(RuntimeError):
    pass


@dataclass(frozen=True)
class RosInstall:
    """Where the ROS installation keeps std_msgs: its prefix, libraries and Python packages."""

    prefix: Path
    lib: Path
    site: Path

    @classmethod
    def find(cls) -> "RosInstall":
        spec = importlib.util.find_spec("std_msgs")
        if spec is None or not spec.submodule_search_locations:
            raise BuildError("std_msgs is not importable: install ROS 2 first "
                             "(pip install 'robot-dashboard[ros]', or source /opt/ros/<distro>)")
        site = Path(list(spec.submodule_search_locations)[0]).parent
        candidates = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
        for prefix in candidates + [Path(sys.prefix)]:
            if (prefix / "lib" / "libstd_msgs__rosidl_generator_c.so").exists():
                return cls(prefix, prefix / "lib", site)
        raise BuildError("found std_msgs' Python package but not its libraries "
                         f"(libstd_msgs__rosidl_generator_c.so) under {candidates + [Path(sys.prefix)]}")

    def include_dirs(self) -> list[Path]:
        # Jazzy installs each package's headers under include/<package>/<package>/...
        root = self.prefix / "include"
        return [root] + sorted(p for p in root.iterdir() if p.is_dir())


def definitions(package: str) -> list[Path]:
    files = sorted((HERE / package / "msg").glob("*.msg"))
    if not files:
        raise BuildError(f"no .msg files in {HERE / package / 'msg'}")
    return files


def source_hash(package: str) -> str:
    digest = hashlib.sha256()
    for path in definitions(package) + [Path(__file__).resolve()]:
        digest.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


def is_current(package: str, install: RosInstall) -> bool:
    stamp = install.site / package / STAMP
    return stamp.exists() and stamp.read_text().strip() == source_hash(package)


def build(package: str, install: RosInstall, log=print) -> None:
    os.environ.setdefault("AMENT_PREFIX_PATH", str(install.prefix))  # the generators' templates
    with tempfile.TemporaryDirectory(prefix=f"{package}-build-") as tmp:
        work = Path(tmp)
        out = work / "gen" / package
        _generate(package, install, work, out)
        libs = _compile(package, install, work, out)
        _install(package, install, out, libs)
    log(f"{package}: typesupport built and installed in {install.lib} and {install.site / package}")


def _generate(package: str, install: RosInstall, work: Path, out: Path) -> None:
    from rosidl_adapter.msg import convert_msg_to_idl
    from rosidl_generator_c.cli import GenerateC
    from rosidl_generator_py.cli import GeneratePython
    from rosidl_typesupport_c.cli import GenerateCTypesupport
    from rosidl_typesupport_fastrtps_c.cli import GenerateFastRTPSCTypesupport
    from rosidl_typesupport_introspection_c.cli import GenerateIntrospectionCTypesupport

    # .msg -> .idl directly: rosidl_adapter's CLI entry point needs catkin_pkg for nothing here.
    source = work / "src" / package
    shutil.copytree(HERE / package, source)
    idl_root = work / "idl"
    idl_files = []
    for msg in definitions(package):
        with contextlib.redirect_stdout(io.StringIO()):  # it narrates every file
            convert_msg_to_idl(source, package, Path("msg") / msg.name, idl_root / "msg")
        idl_files.append(f"{idl_root}:msg/{msg.stem}.idl")
    include_paths = [str(install.prefix / "share")]
    generators = [GenerateC("c"), GenerateFastRTPSCTypesupport("fastrtps_c"),
                  GenerateIntrospectionCTypesupport("introspection_c"), GenerateCTypesupport("c"),
                  GeneratePython("py", typesupport_implementations=["rosidl_typesupport_c"])]
    for generator in generators:
        generator.generate(package, idl_files, include_paths, out)
    (out / "share_idl").mkdir()
    for idl in (idl_root / "msg").glob("*.idl"):
        shutil.copy2(idl, out / "share_idl" / idl.name)


def _compile(package: str, install: RosInstall, work: Path, out: Path) -> dict[str, Path]:
    import numpy

    lib_dir = work / "lib"
    lib_dir.mkdir()
    includes = [f"-I{out.parent}"] + [f"-I{d}" for d in install.include_dirs()]
    includes += [f"-I{sysconfig.get_paths()['include']}", f"-I{numpy.get_include()}"]
    detail = out / "msg" / "detail"

    def lib(name: str) -> str:
        return f"lib{package}__{name}.so"

    def dep(suffix: str) -> list[str]:
        return [f"-l{d}__{suffix}" for d in DEPENDENCIES]

    targets = [  # (file name, compiler, sources, libraries)
        (lib("rosidl_generator_c"), "cc",
         sorted(detail.glob("*__functions.c")) + sorted(detail.glob("*__description.c")),
         ["-lrosidl_runtime_c", "-lrcutils", *dep("rosidl_generator_c")]),
        (lib("rosidl_typesupport_fastrtps_c"), "c++", sorted(detail.glob("*__type_support_c.cpp")),
         [f"-l{package}__rosidl_generator_c", "-lrosidl_typesupport_fastrtps_c",
          "-lrosidl_typesupport_fastrtps_cpp", "-lfastcdr", "-lrmw", "-lrosidl_runtime_c",
          "-lrcutils", *dep("rosidl_typesupport_fastrtps_c"), *dep("rosidl_generator_c")]),
        (lib("rosidl_typesupport_introspection_c"), "cc", sorted(detail.glob("*__type_support.c")),
         [f"-l{package}__rosidl_generator_c", "-lrosidl_typesupport_introspection_c",
          "-lrosidl_runtime_c", *dep("rosidl_typesupport_introspection_c"),
          *dep("rosidl_generator_c")]),
        (lib("rosidl_typesupport_c"), "c++", sorted((out / "msg").glob("*__type_support.cpp")),
         [f"-l{package}__rosidl_generator_c", "-lrosidl_typesupport_c", "-lrcpputils",
          "-lrosidl_runtime_c", "-lrcutils", *dep("rosidl_typesupport_c")]),
        (lib("rosidl_generator_py"), "cc", sorted((out / "msg").glob("_*_s.c")),
         [f"-l{package}__rosidl_generator_c", f"-l{package}__rosidl_typesupport_c",
          "-lrosidl_runtime_c", "-lrcutils", *dep("rosidl_generator_py"), *dep("rosidl_generator_c"),
          *dep("rosidl_typesupport_c")]),
        (f"{package}_s__rosidl_typesupport_c.so", "cc",
         [out / f"_{package}_s.ep.rosidl_typesupport_c.c"],
         [f"-l{package}__rosidl_generator_py", f"-l{package}__rosidl_generator_c",
          f"-l{package}__rosidl_typesupport_c", "-lrosidl_runtime_c", "-lrmw",
          "-lrosidl_typesupport_c", "-lrcutils"]),
    ]
    built = {}
    for name, compiler, sources, libraries in targets:
        if not sources:
            raise BuildError(f"{package}: the generators wrote no sources for {name}")
        command = [compiler, "-shared", "-fPIC", "-O2", "-w", *(["-std=c++17"] if compiler == "c++" else []),
                   *includes, *map(str, sources), "-o", str(lib_dir / name),
                   f"-L{lib_dir}", f"-L{install.lib}", f"-Wl,-rpath,{install.lib}", *libraries]
        result = subprocess.run(command, capture_output=True, text=True)
        if result.returncode != 0:
            raise BuildError(f"{package}: compiling {name} failed:\n{result.stderr[-4000:]}")
        built[name] = lib_dir / name
    return built


def _install(package: str, install: RosInstall, out: Path, libs: dict[str, Path]) -> None:
    python_dir = install.site / package
    if python_dir.exists():
        shutil.rmtree(python_dir)
    (python_dir / "msg").mkdir(parents=True)
    (python_dir / "__init__.py").write_text("")
    for py in (out / "msg").glob("*.py"):
        shutil.copy2(py, python_dir / "msg" / py.name)
    for name, path in libs.items():
        target = python_dir / name if name.startswith(f"{package}_s__") else install.lib / name
        tmp = target.with_suffix(".so.new")
        shutil.copy2(path, tmp)
        os.replace(tmp, target)  # a running process keeps the old file it mapped
    # share/: definitions, type descriptions and an ament index entry, as colcon installs them
    share = install.prefix / "share" / package / "msg"
    share.mkdir(parents=True, exist_ok=True)
    for msg in definitions(package):
        shutil.copy2(msg, share / msg.name)
    for idl in (out / "share_idl").glob("*.idl"):
        shutil.copy2(idl, share / idl.name)
    for description in (out / "msg").glob("*.json"):
        shutil.copy2(description, share / description.name)
    index = install.prefix / "share" / "ament_index" / "resource_index"
    (index / "packages").mkdir(parents=True, exist_ok=True)
    (index / "packages" / package).write_text("")
    (index / "rosidl_interfaces").mkdir(parents=True, exist_ok=True)
    (index / "rosidl_interfaces" / package).write_text(
        "\n".join(f"msg/{m.stem}.idl\nmsg/{m.name}" for m in definitions(package)) + "\n")
    (python_dir / STAMP).write_text(source_hash(package) + "\n")


def ensure_built(log=print) -> None:
    """Build what is missing or out of date (the agent calls this before it needs the types)."""
    install = RosInstall.find()
    for package in PACKAGES:
        if not is_current(package, install):
            log(f"{package}: building its typesupport (once; takes a minute)")
            build(package, install, log)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m robot_agent.ros_types.build", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", action="store_true", help="only report; exit 1 if a build is needed")
    parser.add_argument("--force", action="store_true", help="rebuild even if up to date")
    args = parser.parse_args(argv)
    try:
        install = RosInstall.find()
        for package in PACKAGES:
            current = is_current(package, install)
            if args.check:
                print(f"{package}: {'up to date' if current else 'needs building'}")
                if not current:
                    return 1
            elif args.force or not current:
                build(package, install)
            else:
                print(f"{package}: up to date in {install.site / package}")
    except BuildError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
