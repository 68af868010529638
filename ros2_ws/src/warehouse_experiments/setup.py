"""Build script of the warehouse_experiments ament_python package."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "warehouse_experiments"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/data/nl2ltl", glob("data/nl2ltl/*.md")),
        (f"share/{PACKAGE}/data/nl2ltl/navi", glob("data/nl2ltl/navi/*")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="Warehouse Help maintainers",
    maintainer_email="maintainers@warehouse-help.dev",
    description=(
        "Experiments 1 (NL to LTL) and 2 (fleet help trials), benchmarks and the fleet "
        "observer harness."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "trial_runner = warehouse_experiments.exp2.trial_runner:main",
            "bench_nl2ltl = warehouse_experiments.exp1.benchmark:main",
            "bench_planner = warehouse_experiments.bench.planner:main",
            "bench_detector = warehouse_experiments.bench.detector:main",
            "bench_help_latency = warehouse_experiments.bench.help_latency:main",
        ],
    },
)
