"""Build hook: ship the top-level plugInfo.json inside the wheel.

A source checkout registers with USD's Plug registry through the
`plugInfo.json` at the repository root (its `Root` is the `plugin/` folder).
An installed wheel has no repository root, so the same declaration is copied
into the `lightspeed` package with `Root` rewritten to the package folder.
One file stays the single source of truth.
"""
import json
import os

from setuptools import setup
from setuptools.command.build_py import build_py


class BuildPyWithPlugInfo(build_py):
    def run(self) -> None:
        super().run()
        here = os.path.dirname(os.path.abspath(__file__))
        with open(os.path.join(here, "plugInfo.json"), encoding="utf-8") as f:
            info = json.load(f)
        for plugin in info["Plugins"]:
            plugin["Root"] = "."
        target = os.path.join(self.build_lib, "lightspeed", "plugInfo.json")
        os.makedirs(os.path.dirname(target), exist_ok=True)
        with open(target, "w", encoding="utf-8") as f:
            json.dump(info, f, indent=4)


setup(cmdclass={"build_py": BuildPyWithPlugInfo})
