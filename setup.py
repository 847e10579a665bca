"""Python packaging of roadcalc_ros.

The ROS build (package.xml: ament_cmake, CMakeLists.txt) is the main route: it generates the
messages and installs this Python package, the executables (lib/roadcalc_ros/) and the
configuration (share/roadcalc_ros/config) -- ./setup.sh and `colcon build` both use it.

This file serves the pure-Python route, ``pip install .``: the offline tools (``roadcalc
invert``, ``simulate``, ``compare``, ``measure``) without ROS messages. Bags still carry the custom
message definitions, read from the installed ``share/roadcalc_ros/msg`` files.
"""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "roadcalc_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    description="Virtual road profiles from measured spindle loads (Burger 2013)",
    license="Apache-2.0",
    python_requires=">=3.11",
    packages=find_packages(include=[PACKAGE, f"{PACKAGE}.*"]),
    install_requires=["numpy", "scipy", "PyYAML", "rosbags", "mcap", "mcap-ros2-support",
                      "rainflow", "matplotlib", "asammdf", "pandas",
                      # roadcalc campaign (Dask cluster, progress bar, dashboard)
                      "dask", "distributed", "tqdm", "bokeh",
                      "numba"],  # compiled kernels (issue 12)
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/msg", glob("msg/*.msg")),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.xml")),
        (f"share/{PACKAGE}/config/vehicles", glob("config/vehicles/*.yaml")),
        # the shipped drives (roadcalc_ros/io/resources.py: default bags from an installed package)
        (f"share/{PACKAGE}/bags", glob("bags/*.md")),
        *[(f"share/{PACKAGE}/{d.rstrip('/')}", glob(f"{d}*")) for d in sorted(glob("bags/*/"))],
    ],
    entry_points={"console_scripts": [f"roadcalc = {PACKAGE}.cli:main"]},
)
