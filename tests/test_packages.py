"""Each ROS package's package.xml declares what its Python code imports, as rosdep needs it to
install a workspace: every third-party module a package imports, anywhere in it, maps to a
rosdep key in its exec_depend (or depend) list. The modules are read with `ast`."""

from __future__ import annotations

import ast
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("segment_controller", "plant_sim", "caterpillar_bringup")
# an imported top-level module -> its rosdep key: Debian's python3-* where Debian has the package,
# rosdep's "-pip" keys for what only PyPI has, the ROS package's own name for ROS packages
ROSDEP_KEY = {
    "numpy": "python3-numpy", "yaml": "python3-yaml", "serial": "python3-serial", "numba": "python3-numba",
    "matplotlib": "python3-matplotlib", "tqdm": "python3-tqdm", "cryptography": "python3-cryptography",
    "mcap": "python3-mcap-pip", "foxglove": "python3-foxglove-sdk-pip", "imageio_ffmpeg": "python3-imageio-ffmpeg-pip",
    "dask": "python3-dask", "distributed": "python3-distributed", "pyarrow": "python3-pyarrow-pip",
    "cma": "python3-cma-pip", "mujoco": "python3-mujoco-pip",
}
ROS_PACKAGES = {"rclpy", "caterpillar_msgs", "std_msgs", "diagnostic_msgs", "visualization_msgs", "geometry_msgs",
                "rosgraph_msgs", "rcl_interfaces", "builtin_interfaces", "lifecycle_msgs", *PACKAGES}


def third_party_imports(pkg: str) -> dict[str, str]:
    """top-level module -> one file that imports it, for every module outside the standard library."""
    out: dict[str, str] = {}
    for f in sorted((ROOT / pkg / pkg).rglob("*.py")):
        for node in ast.walk(ast.parse(f.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                [node.module] if isinstance(node, ast.ImportFrom) and not node.level and node.module else [])
            for name in names:
                top = name.split(".")[0]
                if top not in sys.stdlib_module_names and top != pkg:
                    out.setdefault(top, str(f.relative_to(ROOT)))
    return out


def declared(pkg: str) -> set[str]:
    root = ET.parse(ROOT / pkg / "package.xml").getroot()
    return {e.text.strip() for tag in ("exec_depend", "depend") for e in root.iter(tag)}


@pytest.mark.parametrize("pkg", PACKAGES)
def test_package_xml_declares_every_import(pkg):
    have = declared(pkg)
    missing = []
    for module, where in sorted(third_party_imports(pkg).items()):
        key = module if module in ROS_PACKAGES else ROSDEP_KEY.get(module)
        if key is None:
            missing.append(f"{module} (imported in {where}): no rosdep key known; add it to ROSDEP_KEY")
        elif key not in have:
            missing.append(f"{key} (for {module}, imported in {where})")
    assert not missing, f"{pkg}/package.xml lacks: " + "; ".join(missing)


@pytest.mark.parametrize("pkg", PACKAGES)
def test_package_xml_names_the_license_the_repository_ships(pkg):
    root = ET.parse(ROOT / pkg / "package.xml").getroot()
    assert root.findtext("license") == "Apache-2.0"
    assert "Apache License" in (ROOT / "LICENSE").read_text() and "Version 2.0" in (ROOT / "LICENSE").read_text()
