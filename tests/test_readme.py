"""The README's commands, checked against what the project runs."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def bash_fences(text: str) -> list[str]:
    """The bodies of the ```bash fences of a Markdown text, in order."""
    return re.findall(r"^```bash\n(.*?)^```$", text, flags=re.S | re.M)


def test_readme_gives_the_install_line_for_the_report_tests_system_packages():
    fences = bash_fences(README)
    # .ci/run checks that the second fence is the test command; the install line follows it.
    assert "pytest" in fences[1]
    install = fences[2].strip()
    assert install.startswith("sudo apt-get update && sudo apt-get install -y "), install
    readme_packages = set(install.split("install -y ", 1)[1].split())
    # The packages .ci/run installs when chromium or pdftoppm is missing.
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    ci_packages = set(re.findall(r"need\+=\((\S+)\)", ci))
    ci_packages |= set(re.search(r'"\$\{need\[@\]\}" (.*?) >', ci).group(1).split())
    assert {"chromium", "poppler-utils"} <= ci_packages
    assert readme_packages == ci_packages
