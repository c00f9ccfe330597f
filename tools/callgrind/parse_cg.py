"""Per-part instruction counts from a cg_node.py run: parse_cg.py LOG CGFILE [--json OUT]."""
import json, re, subprocess, sys
log, cg = sys.argv[1], sys.argv[2]
meta = json.loads(next(l for l in open(log) if l.startswith("CGLABELS ")).split(" ", 1)[1])
txt = subprocess.run(["callgrind_annotate", "--inclusive=yes", "--threshold=100", cg], capture_output=True, text=True).stdout
ir = {}
for line in txt.splitlines():
    m = re.match(r"\s*([\d,]+)\s+\([\s\d.]+%\)\s+\S*:(cgpart_\d+)(?:\s+\[.*\])?\s*$", line)
    if m:
        ir[m.group(2)] = int(m.group(1).replace(",", ""))
calls = {}
# call counts: from the cg file, 'calls=N' lines after cfn=(id) cgpart_NN
names, cur = {}, None
for line in open(cg):
    m = re.match(r"c?fn=\((\d+)\)(?: (.*))?", line)
    if m:
        if m.group(2):
            names[m.group(1)] = m.group(2).strip()
        cur = names.get(m.group(1)) if line.startswith("cfn=") else None
        continue
    if cur and line.startswith("calls=") and cur.startswith("cgpart_"):
        calls[cur] = calls.get(cur, 0) + int(line.split("=")[1].split()[0])
        cur = None
n = meta["n"]
noop = ir["cgpart_00"] / calls["cgpart_00"] if calls.get("cgpart_00") else 911.0
tot = int(re.search(r"([\d,]+) \(100.0%\)\s+PROGRAM TOTALS", txt).group(1).replace(",", ""))
print(f"PROGRAM TOTAL (instrumented regions) {tot:,} Ir = {tot / n / 1e3:.1f} kIr per step")
rows = []
for k, lab in meta["labels"].items():
    if k not in ir:
        continue
    c = calls.get(k, 0)
    per_call = ir[k] / c - noop if c else 0
    rows.append((lab, c / n, per_call, per_call * c / n))
w = max(len(r[0]) for r in rows)
print(f"{'part':<{w}}  calls/step  kIr/call  kIr/step   (noop trampoline {noop:.0f} Ir subtracted; n = {n} steps, skip {meta['skip']})")
for lab, cps, pc, ps in rows:
    print(f"{lab:<{w}}  {cps:10.3f}  {pc/1e3:8.2f}  {ps/1e3:8.2f}")
if len(sys.argv) > 4:
    json.dump({"meta": meta, "rows": [dict(part=a, calls_per_step=b, kIr_per_call=c / 1e3, kIr_per_step=d / 1e3) for a, b, c, d in rows]},
              open(sys.argv[4], "w"), indent=1)
