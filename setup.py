"""ament_python build of quadnn: the core maths, the message bridge and the ROS 2 nodes."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE_NAME = "quadnn_ros"


def _data_files() -> list[tuple[str, list[str]]]:
    """Install-relative data files; globs over empty or missing folders are dropped."""
    entries = [
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE_NAME}"]),
        (f"share/{PACKAGE_NAME}", ["package.xml"]),
        (f"share/{PACKAGE_NAME}/params", sorted(glob("params/*.yaml"))),
        (f"share/{PACKAGE_NAME}/params/scenarios", sorted(glob("params/scenarios/*.yaml"))),
        (f"share/{PACKAGE_NAME}/params/vehicles", sorted(glob("params/vehicles/*.yaml"))),
        (f"share/{PACKAGE_NAME}/params/clelia_mass", sorted(glob("params/clelia_mass/*.yaml"))),
        (f"share/{PACKAGE_NAME}/params/missions", sorted(glob("params/missions/*.yaml"))),
        (f"share/{PACKAGE_NAME}/launch", sorted(glob("launch/*.py"))),
    ]
    return [(target, files) for target, files in entries if files]


setup(
    name=PACKAGE_NAME,
    version="0.1.0",
    packages=find_packages(exclude=["test*", "bench*"]),
    data_files=_data_files(),
    python_requires=">=3.11",
    install_requires=["numpy", "pyyaml", "matplotlib"],
    zip_safe=True,
    maintainer="quadnn developers",
    maintainer_email="quadnn@example.com",
    description="Adaptive neural-network quadrotor control: numpy core, ROS 2 Jazzy nodes, CLI.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "quadnn = quadnn_ros.cli:main",
            "controller = quadnn_ros.nodes.controller:main",
            "sim = quadnn_ros.nodes.sim:main",
            "recorder = quadnn_ros.nodes.recorder:main",
            "mission = quadnn_ros.nodes.mission:main",
            "replay = quadnn_ros.cli:replay_main",
        ],
    },
)
