"""Build script of the warehouse_sim ament_python package."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "warehouse_sim"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="Warehouse Help maintainers",
    maintainer_email="maintainers@warehouse-help.dev",
    description=(
        "Grid-world warehouse simulator with camera rendering, a conflict detector, "
        "and the Experiment-2 trial runner."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "sim_node = warehouse_sim.sim_node:main",
            "detector_node = warehouse_sim.detector_node:main",
        ],
    },
)
