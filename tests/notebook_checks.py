"""What an executed notebook must not hold: a reader sees either as a red cell."""

from __future__ import annotations


def stray_outputs(nb) -> list[str]:
    """One line per error output and per stderr stream of an executed notebook (nbformat)."""
    found = []
    for i, cell in enumerate(nb.cells):
        for out in cell.get("outputs", []):
            if out.output_type == "error":
                found.append(f"cell {i}: {out.ename}: {out.evalue}")
            elif out.output_type == "stream" and out.name == "stderr":
                found.append(f"cell {i}: stderr {out.text[:300]!r}")
    return found
