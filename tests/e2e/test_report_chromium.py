#!/usr/bin/env python3
# h3d-test: needs mapper
"""`h3d report` end to end, opened in headless Chromium (Debian's `chromium` package).

1. h3d synth -> h3d map -> h3d report, with a damaged angle file and a human clip that was never
   mapped among the good ones: exit status 1; every good clip has its page, figures and
   metrics.json; the two bad ones are listed with their errors in index.html, metrics.json and
   the --summary; the rest are processed.
2. metrics.json's NPR numbers against an independent computation: the seed's NPR evaluated here
   (plain Python) on `h3d fk` of the angle files and `h3d spec` (paper mode) of the human clips,
   both in float64; and against the mean that `h3d map` wrote in NAME.npy.ik.json.
3. Chromium renders index.html and a clip page: screenshots that are not blank, no console
   errors, and (through a copy of each page with a small script injected that writes its
   findings into the DOM, read back with --dump-dom) every image loaded (naturalWidth > 0), the
   tables present, and the clip table sorted by a click on a column header.
Environment: H3D_BIN, H3D_TEST_TMP. Needs only the standard library. Exit 0 = pass, 1 = failure
(each printed), 77 = skipped (/usr/bin/chromium missing).
"""

import json
import math
import os
import re
import shutil
import struct
import subprocess
import sys
import zlib

from h3dtest import check, finish, h3d, read_npy as _read_npy, require_h3d, scratch

require_h3d()
CHROMIUM = "/usr/bin/chromium"
if not os.access(CHROMIUM, os.X_OK):
    print("chromium is not installed (Debian package `chromium`): skipped")
    sys.exit(77)
TMP = scratch("e2e_report_chromium")


def read_npy(path):
    shape, _, data = _read_npy(path)
    return shape, data


def read_png(path):
    """(width, height, rows of RGBA tuples) of an 8-bit RGB or RGBA PNG."""
    with open(path, "rb") as f:
        raw = f.read()
    assert raw[:8] == b"\x89PNG\r\n\x1a\n", path
    p, idat, w, h, ctype = 8, b"", 0, 0, 0
    while p < len(raw):
        n = struct.unpack(">I", raw[p:p + 4])[0]
        kind, body = raw[p + 4:p + 8], raw[p + 8:p + 8 + n]
        if kind == b"IHDR":
            w, h, depth, ctype = struct.unpack(">IIBB", body[:10])
            assert depth == 8 and ctype in (2, 6), (depth, ctype)
        elif kind == b"IDAT":
            idat += body
        p += 12 + n
    bpp = 3 if ctype == 2 else 4
    data = zlib.decompress(idat)
    stride = w * bpp
    prev = bytearray(stride)
    rows = []
    for y in range(h):
        ft = data[y * (stride + 1)]
        line = bytearray(data[y * (stride + 1) + 1:(y + 1) * (stride + 1)])
        for i in range(stride):
            a = line[i - bpp] if i >= bpp else 0
            b = prev[i]
            c = prev[i - bpp] if i >= bpp else 0
            if ft == 1:
                line[i] = (line[i] + a) & 255
            elif ft == 2:
                line[i] = (line[i] + b) & 255
            elif ft == 3:
                line[i] = (line[i] + (a + b) // 2) & 255
            elif ft == 4:
                pa, pb, pc = abs(b - c), abs(a - c), abs(a + b - 2 * c)
                pred = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
                line[i] = (line[i] + pred) & 255
        rows.append(bytes(line))
        prev = line
    return w, h, rows, bpp


def not_blank(path):
    """Fraction of sampled pixels that differ from the top-left one, and distinct colours."""
    w, h, rows, bpp = read_png(path)
    first = rows[0][:3]
    differ, colours, n = 0, set(), 0
    for y in range(0, h, 4):
        r = rows[y]
        for x in range(0, w, 4):
            px = r[x * bpp:x * bpp + 3]
            n += 1
            colours.add(px)
            if px != first:
                differ += 1
    return differ / max(1, n), len(colours)


# --- 1. synth -> map -> report -----------------------------------------------------------------

S, M, R = (os.path.join(TMP, d) for d in ("synth", "mapped", "report"))
r = h3d("synth", "-o", S)
check(r.returncode == 0, f"h3d synth: {r.stderr}")
r = h3d("map", S, "-o", M, "-q")
check(r.returncode == 0, f"h3d map: {r.stderr}")
angles_dir = os.path.join(M, "nao_angles")
good = sorted(f[:-4] for f in os.listdir(angles_dir) if f.endswith(".npy"))
n_motions = len([f for f in os.listdir(os.path.join(S, "new_joints")) if f.endswith(".npy")])
check(n_motions >= 32 and len(good) == n_motions, f"{n_motions} mapped clips, got {good}")
if len(good) != n_motions:
    sys.exit(1)
# Bad inputs among the good ones: a truncated angle file, a damaged human file (with an angle file),
# and a human clip that was never mapped.
damaged = good.pop(0)
with open(os.path.join(angles_dir, damaged + ".npy"), "rb") as f:
    head = f.read()[:200]
with open(os.path.join(angles_dir, damaged + ".npy"), "wb") as f:
    f.write(head)
with open(os.path.join(S, "new_joints", "h3d_badhuman.npy"), "wb") as f:
    f.write(b"\x93NUMPY this is not a header")
shutil.copy(os.path.join(angles_dir, good[0] + ".npy"), os.path.join(angles_dir, "h3d_badhuman.npy"))
shutil.copy(os.path.join(S, "new_joints", good[1] + ".npy"), os.path.join(S, "new_joints", "h3d_unmapped.npy"))
BAD = (damaged, "h3d_badhuman", "h3d_unmapped")

summary_path = os.path.join(TMP, "summary.json")
r = h3d("report", M, "--human", S, "-o", R, "-q", "--summary", summary_path, "--frames", "0,10")
print(r.stderr.strip())
check(r.returncode == 1, f"exit status 1 with bad clips, got {r.returncode}")
check(all(b in r.stderr for b in BAD), "the failures are listed on stderr")
index = os.path.join(R, "index.html")
check(os.path.isfile(index), "index.html written")
with open(os.path.join(R, "metrics.json")) as f:
    metrics = json.load(f)
clips = {c["name"]: c for c in metrics["clips"]}
check(len(clips) == n_motions + 2, f"{n_motions + 2} clips in metrics.json, got {sorted(clips)}")
check(metrics["corpus"]["ok"] == n_motions - 1 and metrics["corpus"]["failed"] == 3, f"corpus totals {metrics['corpus']}")
check([c["status"] for c in metrics["clips"][:3]] == ["failed"] * 3, "failed clips first")
npr_order = [c["npr"]["total"] for c in metrics["clips"][3:]]
check(npr_order == sorted(npr_order, reverse=True), "worst first by mean NPR")
for name in BAD:
    c = clips.get(name, {})
    check(c.get("status") == "failed" and c.get("error"), f"{name}: failed with an error: {c}")
check("truncated" in clips.get(damaged, {}).get("error", ""), f"the damaged angle file's reason: {clips.get(damaged)}")
check("new_joints/h3d_badhuman.npy" in clips.get("h3d_badhuman", {}).get("error", ""),
      f"the damaged human file named: {clips.get('h3d_badhuman')}")
check("no joint angles" in clips.get("h3d_unmapped", {}).get("error", ""), "the unmapped clip's reason")
with open(summary_path) as f:
    summ = json.load(f)
check(summ["failed"] == 3 and summ["ok"] == n_motions - 1, f"summary ok/failed: {summ['ok']}/{summ['failed']}")
errors = " ".join(x.get("error", "") for x in summ["results"])
check(all(b in errors for b in BAD), "the summary names every failure")
with open(index) as f:
    index_html = f.read()
for name in clips:
    page = clips[name]["page"]
    check(os.path.isfile(os.path.join(R, page)), f"{name}: page {page}")
    check(f'href="{page}"' in index_html, f"{name}: linked from index.html")
for b in BAD:
    check(clips.get(b, {}).get("error", "x")[-30:] in index_html, f"{b}: the error is on the corpus page")
for name in good:
    d = os.path.join(R, "clips", name)
    for fig in ("npr_heatmap.png", "stick_figures.png", "trajectories.png", "joint_angles.png",
                "joint_velocities.png", "timeline.png", "metrics.json"):
        check(os.path.isfile(os.path.join(d, fig)), f"{name}: {fig}")

# --- 2. NPR against an independent computation ------------------------------------------------

F, P = os.path.join(TMP, "fk"), os.path.join(TMP, "spec")
r = h3d("fk", angles_dir, "-o", F, "--float64", "-q")
r2 = h3d("spec", S, "-o", P, "--float64", "-q")
SCALE = [219.6, 219.6, 248.09, 248.09]
for name in good:
    _, pred = read_npy(os.path.join(F, name + ".npy.f64.npy"))
    _, target = read_npy(os.path.join(P, "limb_spec", name + ".npy.f64.npy"))
    T = len(pred) // 28
    total = trans = quat = 0.0
    pos = [0.0] * 4
    for t in range(T):
        lt = lq = 0.0
        for k in range(4):
            p = pred[t * 28 + 7 * k:t * 28 + 7 * k + 7]
            q = target[t * 28 + 7 * k:t * 28 + 7 * k + 7]
            d2 = sum((p[i] - q[i]) ** 2 for i in range(3))
            pos[k] += math.sqrt(d2) / T
            lt += SCALE[k] / 6 * d2
            nq = math.sqrt(sum(x * x for x in q[3:]))
            w = abs(sum(p[3 + i] * q[3 + i] / nq for i in range(4)))
            lq += 2 * math.degrees(math.acos(min(w, 1 - 1e-6))) / 4
        trans += lt / T
        quat += lq / T
        total += (lt + lq) / T
    got = clips[name]["npr"]
    check(abs(got["total"] - total) <= 1e-6 * max(1.0, total), f"{name}: NPR {got['total']} vs independent {total}")
    check(abs(got["trans"] - trans) <= 1e-6 * max(1.0, trans), f"{name}: L_trans {got['trans']} vs {trans}")
    for k, limb in enumerate(("left_arm", "right_arm", "left_leg", "right_leg")):
        g = got["limbs"][limb]["position"]
        check(abs(g - pos[k]) <= 1e-6 * max(1.0, pos[k]), f"{name} {limb}: position {g} vs {pos[k]}")
    with open(os.path.join(angles_dir, name + ".npy.ik.json")) as f:
        ik = json.load(f)
    check(abs(ik["mean"]["npr"] - got["total"]) <= 0.01 * ik["mean"]["npr"],
          f"{name}: NPR {got['total']} vs h3d map's {ik['mean']['npr']}")

# --- 3. Chromium -------------------------------------------------------------------------------

CHECK_SCRIPT = r"""<script>
window.__h3dErrors = [];
window.addEventListener('error', function(e){ window.__h3dErrors.push(String(e.message || e.type)); }, true);
(function(){ var ce = console.error; console.error = function(){ window.__h3dErrors.push(Array.prototype.join.call(arguments, ' ')); ce.apply(console, arguments); }; })();
window.addEventListener('load', function(){
  var imgs = Array.prototype.map.call(document.images, function(i){ return {src: i.getAttribute('src'), ok: i.complete && i.naturalWidth > 0, w: i.naturalWidth}; });
  var tables = Array.prototype.map.call(document.querySelectorAll('table'), function(t){ return {id: t.id, rows: t.rows.length}; });
  var sorted = null, t = document.getElementById('clips');
  if (t) {
    var col = -1;
    Array.prototype.forEach.call(t.tHead.rows[0].cells, function(c, i){ if (c.textContent.trim() == 'frames') col = i; });
    t.tHead.rows[0].cells[col].click();
    sorted = Array.prototype.map.call(t.tBodies[0].rows, function(r){ return parseFloat(r.cells[col].getAttribute('data-v')); });
  }
  var pre = document.createElement('pre');
  pre.id = 'h3d-check';
  pre.textContent = JSON.stringify({images: imgs, tables: tables, sorted: sorted, errors: window.__h3dErrors});
  document.body.appendChild(pre);
});
</script>"""


def chromium(url, *extra):
    prof = os.path.join(TMP, "profile-%d" % len(os.listdir(TMP)))
    os.makedirs(prof)
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           "--disable-extensions", "--user-data-dir=" + prof, "--enable-logging=stderr", "--v=0",
           *extra, url]
    try:
        return subprocess.run(cmd, capture_output=True, text=True, errors="replace", timeout=180)
    except subprocess.TimeoutExpired:
        check(False, f"chromium timed out on {url}")
        return None


def console_errors(stderr):
    bad = []
    for line in stderr.splitlines():
        if "CONSOLE" in line or "Uncaught" in line or "net::ERR" in line or "Failed to load" in line:
            bad.append(line)
    return bad


pages = [("index.html", index), ("clip page", os.path.join(R, clips[good[0]]["page"])),
         ("failed clip page", os.path.join(R, clips[damaged]["page"]))]
for label, path in pages:
    shot = os.path.join(TMP, label.replace(" ", "_") + ".png")
    res = chromium("file://" + path, "--window-size=1280,2400", "--screenshot=" + shot)
    if res is None:
        continue
    check(os.path.isfile(shot), f"{label}: screenshot written ({res.stderr[-300:]})")
    if os.path.isfile(shot):
        frac, ncol = not_blank(shot)
        print(f"{label}: screenshot {frac:.1%} non-background pixels, {ncol} colours")
        check(frac > 0.01 and ncol > 5, f"{label}: screenshot is not blank ({frac:.3%}, {ncol} colours)")
    errs = console_errors(res.stderr)
    check(not errs, f"{label}: no console errors: {errs}")
    # The same page with the checking script, beside it (same relative image paths).
    with open(path) as f:
        html = f.read()
    probe = os.path.join(os.path.dirname(path), "_h3d_check.html")
    with open(probe, "w") as f:
        f.write(html.replace("<head>", "<head>\n" + CHECK_SCRIPT, 1))
    res = chromium("file://" + probe, "--dump-dom", "--virtual-time-budget=10000")
    os.remove(probe)
    if res is None:
        continue
    m = re.search(r'<pre id="h3d-check">(.*?)</pre>', res.stdout, re.S)
    if not check(m is not None, f"{label}: the check script ran (stderr: {res.stderr[-300:]})"):
        continue
    found = json.loads(m.group(1).replace("&quot;", '"').replace("&lt;", "<").replace("&gt;", ">").replace("&amp;", "&"))
    check(not found["errors"], f"{label}: no script errors: {found['errors']}")
    check(not console_errors(res.stderr), f"{label}: no console errors: {console_errors(res.stderr)}")
    bad_imgs = [i for i in found["images"] if not i["ok"]]
    check(not bad_imgs, f"{label}: every image loads: {bad_imgs}")
    ids = {t["id"]: t["rows"] for t in found["tables"]}
    if label == "index.html":
        check(ids.get("clips") == n_motions + 3,
              f"index.html: clip table with {n_motions + 2} rows + header: {ids}")
        check("totals" in ids, "index.html: totals table")
        check(len(found["images"]) >= 1, "index.html: the corpus figure")
        s = found["sorted"]
        check(s is not None and s == sorted(s, reverse=True), f"index.html: sorted by frames on click: {s}")
    elif label == "clip page":
        for t in ("summary", "limbs", "joints", "collisions", "hip", "feet", "bones"):
            check(t in ids, f"clip page: table {t}: {sorted(ids)}")
        check(ids.get("joints") == 22, f"clip page: 21 joints + header: {ids.get('joints')}")
        check(len(found["images"]) == 6, f"clip page: 6 figures: {found['images']}")
        check(all(i["w"] > 100 for i in found["images"]), "clip page: figures have their size")

finish("report e2e")
