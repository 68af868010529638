"""Build script of the warehouse_bringup ament_python package."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "warehouse_bringup"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.py")),
        (f"share/{PACKAGE}/scenarios", glob("scenarios/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="Warehouse Help maintainers",
    maintainer_email="maintainers@warehouse-help.dev",
    description=(
        "Bringup of the warehouse fleet: the process launcher with supervision, launch "
        "files, fleet and scenario files."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "launch_fleet = warehouse_bringup.fleet:main",
        ],
    },
)
