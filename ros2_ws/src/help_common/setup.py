"""Build script of the help_common ament_python package."""


from setuptools import find_packages, setup

PACKAGE = "help_common"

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
        "The fleet's wire contract: topic and service names, QoS profiles, message "
        "conversions, protocol constants and capability parsing."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
        ],
    },
)
