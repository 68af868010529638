"""Build script of the warehouse_viz ament_python package."""

from setuptools import find_packages, setup

PACKAGE = "warehouse_viz"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="Warehouse Help maintainers",
    maintainer_email="maintainers@warehouse-help.dev",
    description=(
        "Live views of the fleet: /map and /fleet/markers for RViz, a terminal top-down view "
        "and animated GIFs of recorded trials."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "viz_node = warehouse_viz.viz_node:main",
        ],
    },
)
