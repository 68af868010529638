"""Build script of the help_agent ament_python package."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "help_agent"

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
    description=("Decentralised fleet help protocol: robot nodes that ask for help and answer "
                 "with STL/MILP-priced offers, with grammar-constrained LLM reasoning."),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "robot_node = help_agent.robot_node:main",
            "llm_node = help_agent.llm_node:main",
        ],
    },
)
