#!/usr/bin/env bash
# Makes cbw-plot-sans.ttf, the font of cbw's plots and picture titles: a subset of DejaVu Sans
# 2.37 (Debian package fonts-dejavu-core 2.37-6, /usr/share/fonts/truetype/dejavu/DejaVuSans.ttf)
# with the glyphs the plots use, renamed "CbwPlot Sans" as the Bitstream Vera licence asks of a
# modified font (LICENSE-DejaVu.txt). Needs Python 3; installs fontTools into a temporary venv.
#
#   bash crates/cbwloss/assets/fonts/make_font.sh [SOURCE.ttf]
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
src="${1:-/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf}"
venv="$(mktemp -d)"
trap 'rm -rf "$venv"' EXIT
python3 -m venv "$venv"
"$venv/bin/pip" install --quiet 'fonttools==4.69.1'
# ASCII, and: ° ± ² ³ µ · × – — … − ≤ ≥ ≈ → ∞ δ λ σ ε
"$venv/bin/pyftsubset" "$src" \
    --unicodes='U+0020-007E,U+00B0,U+00B1,U+00B2,U+00B3,U+00B5,U+00B7,U+00D7,U+2013,U+2014,U+2026,U+2212,U+2264,U+2265,U+2248,U+2192,U+221E,U+03B4,U+03BB,U+03C3,U+03B5' \
    --layout-features='' --legacy-kern --drop-tables+=MATH,GSUB,GPOS,GDEF --no-hinting \
    --name-IDs='0,1,2,3,4,5,6,13,14,16,17' --name-languages='*' \
    --output-file="$venv/subset.ttf"
"$venv/bin/python" - "$venv/subset.ttf" "$here/cbw-plot-sans.ttf" <<'PY'
import sys
from fontTools.ttLib import TTFont
font = TTFont(sys.argv[1], recalcTimestamp=False)
names = {
    1: "CbwPlot Sans",
    3: "CbwPlot Sans 2.37 subset",
    4: "CbwPlot Sans",
    6: "CbwPlotSans",
    16: "CbwPlot Sans",
}
table = font["name"]
for rec in table.names:
    if rec.nameID in names:
        rec.string = names[rec.nameID]
    elif rec.nameID == 5:
        rec.string = "Version 2.37; subset of DejaVu Sans for cbw plots"
for rec in table.names:
    if rec.nameID in (1, 3, 4, 6, 16, 17, 2):
        text = rec.toUnicode()
        assert "Bitstream" not in text and "Vera" not in text and "DejaVu" not in text, text
font.save(sys.argv[2])
PY
ls -l "$here/cbw-plot-sans.ttf"
