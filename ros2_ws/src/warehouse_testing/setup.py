"""Build script of the warehouse_testing ament_python package."""

from setuptools import find_packages, setup

PACKAGE = "warehouse_testing"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml", "README.md"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="Warehouse Help maintainers",
    maintainer_email="maintainers@warehouse-help.dev",
    description=(
        "Test support: ROS domain allocator, readiness waits, process health checks and "
        "strict optional dependencies."
    ),
    license="Apache-2.0",
    entry_points={"console_scripts": []},
)
