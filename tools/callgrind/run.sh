#!/bin/bash
# run.sh NAME CHECKOUT SCRIPT ARGS...: one callgrind run of SCRIPT (beside this file) with the
# package of CHECKOUT first on the path; writes NAME.log, NAME.<pid>.cg, NAME.table (per part).
# PY: the python (default: CHECKOUT/.venv/bin/python, else this repo's .venv).
here=$(cd "$(dirname "$0")" && pwd)
name=$1; co=$(cd "$2" && pwd); script=$3; shift 3
py=${PY:-$co/.venv/bin/python}
[ -x "$py" ] || py=$here/../../.venv/bin/python
rm -f "$name".*.cg
PYTHONPATH=$co valgrind --tool=callgrind --trace-children=yes --instr-atstart=no \
  --callgrind-out-file="$PWD/$name.%p.cg" "$py" "$here/$script" "$@" > "$name.log" 2>&1
python3 "$here/parse_cg.py" "$name.log" "$(ls -S "$name".*.cg | head -1)" "$name.json" | tee "$name.table"
