"""robosuite_peg: visual-tactile peg-in-hole benchmark (Tang et al., Machines 2025) as a robosuite plugin."""

from setuptools import find_packages, setup

setup(
    name="robosuite_peg",
    version="0.1.0",
    description="PegInHoleMultiShape robosuite task, admittance controller and visual-tactile SAC pipeline",
    long_description=open("README.md", encoding="utf-8").read() if __import__("os").path.exists("README.md") else "",
    long_description_content_type="text/markdown",
    python_requires=">=3.10",
    packages=find_packages(include=["robosuite_peg", "robosuite_peg.*"]),
    package_data={"robosuite_peg": ["models/assets/*.xml", "controllers/*.json"]},
    install_requires=[
        # Pins that work together here (see README "Versions"): mujoco 4.x breaks robosuite 1.5.2.
        "robosuite==1.5.2",
        "mujoco==3.3.7",
        "numpy>=1.24,<2",
        "scipy>=1.10",
        "gymnasium>=1.0,<2",
        "stable-baselines3>=2.4,<3",
        # torch 2.13.0 is the CPU build on disk here; any 2.x >= 2.2 works.
        "torch>=2.2,<=2.13.0",
        "opencv-python-headless>=4.8",
        "h5py>=3.9",
        "imageio>=2.31",
        "matplotlib>=3.7",
        "tqdm>=4.65",
        # TensorBoard scalars of the fusion and SAC training runs.
        "tensorboard>=2.14",
    ],
    extras_require={"dev": ["pytest>=8", "ruff>=0.5"]},
    entry_points={"console_scripts": ["robosuite-peg=robosuite_peg.cli:main"]},
)
