"""The airship MAVLink dialect: XML source, generated Python module, and how to regenerate it.

``airship.xml`` (beside this file) includes pymavlink's ``development.xml`` (``common.xml`` plus
what is still in development there, of which the service uses the standard modes protocol:
AVAILABLE_MODES, CURRENT_MODE, MAV_CMD_DO_SET_STANDARD_MODE); ``airship_dialect.py``
is what pymavlink's mavgen generates from it (MAVLink 2, Python). The generated file is
committed; ``tests/test_mavlink_dialect.py`` regenerates it and checks it is identical, so
the two cannot drift apart. ``python -m airship_fc.mavlink.dialect [--install]`` regenerates
it (and with ``--install`` also copies it into pymavlink's dialect folder so that MAVProxy's
``--dialect airship`` and ``mavlogdump.py --dialect airship`` find it).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
from pathlib import Path

import pymavlink.dialects.v20 as v20
from pymavlink.generator import mavgen, mavparse

HERE = Path(__file__).resolve().parent
XML = HERE / "airship.xml"
GENERATED = HERE / "airship_dialect.py"
DIALECT_NAME = "airship"


def generate(output: Path) -> None:
    """Run pymavlink's mavgen on airship.xml, writing a Python module to ``output``."""
    with tempfile.TemporaryDirectory() as tmp:
        # mavgen resolves <include> next to the including file: put ours beside common.xml's copy
        src = Path(v20.__file__).parent
        for name in ("development.xml", "common.xml", "standard.xml", "minimal.xml"):
            shutil.copy(src / name, Path(tmp) / name)
        xml = Path(tmp) / f"{DIALECT_NAME}.xml"
        shutil.copy(XML, xml)
        opts = mavgen.Opts(str(Path(tmp) / "out.py"), wire_protocol=mavparse.PROTOCOL_2_0, language="Python",
                           validate=False)
        if not mavgen.mavgen(opts, [str(xml)]):
            raise RuntimeError("mavgen failed on airship.xml")
        text = (Path(tmp) / "out.py").read_text()
    # mavgen stamps the temporary path of the XML into the module: make it reproducible
    text = text.replace(str(xml), f"{DIALECT_NAME}.xml")
    output.write_text(text)


def install_into_pymavlink() -> Path:
    """Copy the generated module (and the XML) into pymavlink's v20 dialect folder."""
    dest = Path(v20.__file__).parent
    shutil.copy(GENERATED, dest / f"{DIALECT_NAME}.py")
    shutil.copy(XML, dest / f"{DIALECT_NAME}.xml")
    return dest / f"{DIALECT_NAME}.py"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m airship_fc.mavlink.dialect", description=__doc__.split("\n\n")[0])
    p.add_argument("--install", action="store_true", help="also install into pymavlink (for MAVProxy, mavlogdump)")
    args = p.parse_args(argv)
    generate(GENERATED)
    print(f"generated {GENERATED}")
    if args.install:
        print(f"installed {install_into_pymavlink()}  (use --dialect {DIALECT_NAME})")
    return 0


if __name__ == "__main__":  # pragma: no cover
    os.environ.setdefault("MAVLINK20", "1")
    sys.exit(main())
