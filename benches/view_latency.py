"""Times an edit on `illum view`: from the POST until the edited local PNG is
served (its 1-spp preview, then the complete one), until the edit's first
global frame (rendered right after the preview, before the complete local
image), and the global spp reached 5 s after the edit. Three edits of the
`light` material's emission (scenes/cornell.toml).
Usage: illum view scenes/cornell.toml --width 512 --height 512 --port 0, then
python3 benches/view_latency.py URL"""
import json, sys, time, urllib.request
url = sys.argv[1].rstrip("/")
def state():
    return json.load(urllib.request.urlopen(url + "/api/state"))
def wait(cond, limit=600):
    t = time.time()
    while time.time() - t < limit:
        s = state()
        if cond(s):
            return s
        time.sleep(0.005)
    raise SystemExit("timeout")
wait(lambda s: s["global"] is not None)           # the start-up renders are done
for i, e in enumerate([[30, 20, 10], [10, 8, 4], [25, 20, 9]]):
    body = json.dumps({"materials": [{"name": "light", "emission": e}]}).encode()
    t0 = time.time()
    r = json.load(urllib.request.urlopen(urllib.request.Request(url + "/api/edit", body, {"Content-Type": "application/json"})))
    g = r["generation"]
    # The three events come in either order: poll for all of them at once.
    t_preview = t_local = t_global = None
    while None in (t_preview, t_local, t_global):
        if time.time() - t0 > 600:
            raise SystemExit("timeout")
        s = state()
        local, glob = s["local"], s["global"]
        if t_preview is None and local and local["generation"] == g:
            png = urllib.request.urlopen(url + "/local.png").read()
            t_preview = time.time() - t0
        if t_local is None and local and local["generation"] == g and local["complete"]:
            png = urllib.request.urlopen(url + "/local.png").read()
            t_local = time.time() - t0
        if t_global is None and glob and glob["generation"] == g:
            first_spp = glob["spp"]
            t_global = time.time() - t0
        time.sleep(0.005)
    time.sleep(max(0.0, 5.0 - (time.time() - t0)))
    spp_5s = state()["global"]["spp"]
    print(f"edit {g}: first local PNG (the 1-spp preview where spp > 1) served after {t_preview:.3f} s; complete local PNG served after {t_local:.3f} s ({len(png)} bytes), first global frame ({first_spp} spp) after {t_global:.3f} s; global spp 5 s after the edit: {spp_5s}")
