from setuptools import find_packages, setup

package_name = "plant_sim"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={package_name: ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{package_name}"]),
        (f"share/{package_name}", ["package.xml"]),
    ],
    install_requires=["setuptools", "numpy", "pyserial", "pyyaml", "mujoco"],
    zip_safe=True,
    maintainer="Caterpillar team",
    maintainer_email="caterpillar@example.com",
    description="Chain physics of the caterpillar model (eq. 2.1-2.5) and the plant node.",
    license="Apache-2.0",
    entry_points={"console_scripts": ["plant_node = plant_sim.node:main"]},
)
