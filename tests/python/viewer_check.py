"""Drives the web viewer at `/` in headless Chromium (Playwright over CDP) for tests/it/serve_viewer.rs.

Loads the page without the API key (the model list's 401 must show the API's message), enters
the key, submits a scan file, waits for the answer, and checks that every number the page shows
equals the API's answer (the answer the page received, and the quality block of a second,
direct call), that at least --min-pixels pixels of each layer's colour were drawn, that a
reference overlay draws and colours by distance, and that a bad file shows the API's own
message; then that the API reference at /docs draws every operation of /openapi.json with
nothing fetched from another host. Writes a screenshot. Prints a JSON summary; exits non-zero
on the first failed check.

Usage: viewer_check.py REST_HOST:PORT GRPC_HOST:PORT SCAN REFERENCE BAD KEY SCREENSHOT MIN_PIXELS
(the gRPC address is not used: the arguments are those of every served-test script).
"""

import json
import os
import sys
import urllib.error
import urllib.request

from playwright.sync_api import sync_playwright

COUNT_PIXELS = """(colours) => {
  const gl = document.querySelector('#view canvas');
  const c = document.createElement('canvas');
  c.width = gl.width; c.height = gl.height;
  const ctx = c.getContext('2d');
  ctx.drawImage(gl, 0, 0);
  const d = ctx.getImageData(0, 0, c.width, c.height).data;
  const counts = {};
  for (const [name, [r, g, b]] of Object.entries(colours)) {
    let n = 0;
    for (let i = 0; i < d.length; i += 4) {
      if (Math.abs(d[i] - r) <= 12 && Math.abs(d[i + 1] - g) <= 12 && Math.abs(d[i + 2] - b) <= 12) n++;
    }
    counts[name] = n;
  }
  return counts;
}"""

COLOURS = {"observed": [40, 120, 255], "predicted": [255, 120, 0], "reference": [0, 190, 80]}


def fail(message):
    print(f"viewer check failed: {message}", file=sys.stderr)
    sys.exit(1)


def check(condition, message):
    if not condition:
        fail(message)


def api(url, body=None, media_type=None, key=None):
    """(status, JSON body) of a direct call to the API."""
    headers = {"Accept": "application/json"}
    if media_type:
        headers["Content-Type"] = media_type
    if key:
        headers["Authorization"] = f"Bearer {key}"
    request = urllib.request.Request(url, data=body, headers=headers, method="POST" if body is not None else "GET")
    try:
        with urllib.request.urlopen(request, timeout=60) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read())


def at(obj, path):
    for part in path.split("."):
        obj = obj[part]
    return obj


def shown(page, table):
    """The (data-key, value) of every number cell of a table."""
    return page.eval_on_selector_all(
        f"#{table} td[data-key]", "cells => cells.map(c => [c.dataset.key, JSON.parse(c.dataset.value)])"
    )


def main():
    rest, _grpc, scan, reference, bad, key, screenshot, min_pixels = sys.argv[1:9]
    url = f"http://{rest}"
    min_pixels = int(min_pixels)
    summary = {}
    with sync_playwright() as p:
        browser = p.chromium.launch(
            executable_path=os.environ.get("ARANET_CHROMIUM", "/usr/bin/chromium"),
            args=["--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--no-sandbox"],
        )
        page = browser.new_page(viewport={"width": 1280, "height": 960})
        console = []
        page.on("console", lambda m: console.append(f"{m.type}: {m.text}"))
        page.on("pageerror", lambda e: console.append(f"pageerror: {e}"))
        page.goto(url + "/")

        # Without the key the model list is refused: the page shows the API's 401 message.
        page.wait_for_selector("#error:not([hidden])", timeout=30_000)
        status, body = api(url + "/v1/models")
        check(status == 401, f"the server was meant to need a key, /v1/models answered {status}")
        got = page.get_attribute("#error", "data-message")
        check(got == body["error"]["message"], f"401 shown as {got!r}, the API says {body['error']['message']!r}")
        check(page.get_attribute("#error", "data-status") == "401", "the 401 status is not shown")
        summary["unauthorised"] = got

        page.fill("#api-key", key)
        page.dispatch_event("#api-key", "change")
        page.wait_for_function("document.querySelector('#model').options.length > 0", timeout=30_000)
        model = page.input_value("#model")
        status, models = api(url + "/v1/models", key=key)
        default = [m["name"] for m in models["models"] if m["default"]]
        check(model in default, f"the page chose {model}, the server's default is {default}")

        # A scan: the page's answer is drawn and every number shown is the answer's.
        # The completion calls pass through here, so the check sees the answer the page got.
        answers = []

        def keep(route):
            response = route.fetch()
            answers.append((response.status, response.body()))
            route.fulfill(response=response)

        page.route("**/complete", keep)
        page.set_input_files("#scan-file", scan)
        page.click("#complete")
        page.wait_for_selector("#status[data-state=done]", timeout=60_000)
        check(len(answers) == 1 and answers[0][0] == 200, f"the page's calls: {[a[0] for a in answers]}")
        answer = json.loads(answers[0][1])
        cells = shown(page, "quality") + shown(page, "timing") + shown(page, "summary")
        check(len(cells) >= 15, f"only {len(cells)} numbers shown")
        expected_summary = {
            "points": len(answer["points"]),
            "predicted": sum(1 for s in answer["source"] if s == 1),
        }
        for k, v in cells:
            want = expected_summary[k] if k in expected_summary else at(answer, k)
            check(v == want, f"{k} shown as {v}, the answer has {want}")
        keys = [k for k, _ in cells]
        for k in ["quality.seam_gap", "quality.expected_gt_to_pre.value", "quality.expected_gt_to_pre.low",
                  "quality.expected_gt_to_pre.high", "timing_ms.inference", "batch_size"]:
            check(k in keys, f"{k} is not shown")
        # The same scan sent directly: the same quality block.
        with open(scan, "rb") as f:
            status, direct = api(url + f"/v1/models/{model}/complete", f.read(), "application/octet-stream", key)
        check(status == 200, f"direct call answered {status}")
        for k, v in shown(page, "quality"):
            check(v == at(direct, k), f"{k} shown as {v}, a direct call answers {at(direct, k)}")
        counts = page.evaluate(COUNT_PIXELS, COLOURS)
        for layer in ["observed", "predicted"]:
            check(counts[layer] >= min_pixels, f"{counts[layer]} {layer} pixels drawn (want ≥ {min_pixels}); console {console}")
        shown_cells = dict(cells)
        summary["answer"] = {"points": len(answer["points"]), "predicted": expected_summary["predicted"], "pixels": counts,
                             "model": shown_cells.get("model"), "version": shown_cells.get("version")}
        check(page.get_attribute("#download", "href").startswith("blob:"), "no PLY download")

        # Toggling a layer hides it.
        page.uncheck("#show-predicted")
        hidden = page.evaluate(COUNT_PIXELS, COLOURS)
        check(hidden["predicted"] < min_pixels // 4, f"hidden predicted layer still draws {hidden['predicted']} pixels")
        page.check("#show-predicted")

        # A reference overlay, then the completion coloured by its distance to it.
        page.set_input_files("#reference-file", reference)
        page.wait_for_function("!document.querySelector('#show-reference').disabled", timeout=30_000)
        page.wait_for_timeout(200)
        counts = page.evaluate(COUNT_PIXELS, COLOURS)
        check(counts["reference"] >= min_pixels, f"{counts['reference']} reference pixels drawn")
        page.uncheck("#show-reference")
        page.check("#by-distance")
        page.wait_for_selector("#legend:not([hidden])", timeout=30_000)
        legend = page.text_content("#legend")
        check("distance to the reference" in legend, legend)
        coloured = page.evaluate(COUNT_PIXELS, COLOURS)
        check(coloured["predicted"] < counts["predicted"], "the distance colouring left the predicted colour")
        summary["reference"] = {"pixels": counts["reference"], "legend": legend}
        page.uncheck("#by-distance")
        page.check("#show-reference")
        page.wait_for_timeout(200)
        page.screenshot(path=screenshot)

        # A bad file: the API's own message.
        page.set_input_files("#scan-file", bad)
        page.click("#complete")
        page.wait_for_selector("#error:not([hidden])", timeout=30_000)
        with open(bad, "rb") as f:
            status, body = api(url + f"/v1/models/{model}/complete", f.read(), "application/x-ply", key)
        got = page.get_attribute("#error", "data-message")
        check(status == 400, f"the bad file answered {status}")
        check(got == body["error"]["message"], f"bad file shown as {got!r}, the API says {body['error']['message']!r}")
        check(page.get_attribute("#error", "data-status") == "400", "the 400 status is not shown")
        summary["bad_file"] = got
        errors = [c for c in console if c.startswith("pageerror")]
        check(not errors, f"page errors: {errors}")

        # The API reference at /docs: Swagger UI draws the server's own OpenAPI document, every
        # file from this server.
        docs = browser.new_page(viewport={"width": 1280, "height": 960})
        requested = []
        docs.on("request", lambda r: requested.append(r.url))
        docs.on("pageerror", lambda e: console.append(f"docs pageerror: {e}"))
        docs.goto(url + "/docs")
        docs.wait_for_selector(".swagger-ui .info .title", timeout=30_000)
        docs.wait_for_selector(".opblock", timeout=30_000)
        _, spec = api(url + "/openapi.json")
        title = docs.text_content(".swagger-ui .info .title")
        check(spec["info"]["title"] in title, f"/docs shows {title!r}, the document says {spec['info']['title']!r}")
        operations = docs.eval_on_selector_all(".opblock", "els => els.length")
        verbs = {"get", "put", "post", "delete", "patch", "head", "options", "trace"}
        listed = sum(len(verbs & item.keys()) for item in spec["paths"].values())
        check(operations == listed, f"/docs lists {operations} operations, the document {listed}")
        foreign = [u for u in requested if not u.startswith(url + "/")]
        check(not foreign, f"/docs fetched from another host: {foreign}")
        errors = [c for c in console if c.startswith("docs pageerror")]
        check(not errors, f"/docs page errors: {errors}")
        summary["docs"] = {"title": title, "operations": operations, "requests": len(requested)}
        browser.close()
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
