"""Run a scenario on a csdlab server and read its trace: the standard library only.

    CSDLAB_URL=http://127.0.0.1:8080 CSDLAB_TOKEN=csdlab_... python3 csdlab_client.py

Make a token with `csdlab token create --user you`. Errors come back as
application/problem+json: `detail`, and `errors` naming each bad field.
"""

import csv
import io
import json
import os
import time
import urllib.error
import urllib.request

URL = os.environ.get("CSDLAB_URL", "http://127.0.0.1:8080")
TOKEN = os.environ["CSDLAB_TOKEN"]


def call(method, path, body=None):
    """The answer's body; a problem+json answer raises with its detail and fields."""
    request = urllib.request.Request(URL + path, method=method)
    request.add_header("Authorization", "Bearer " + TOKEN)
    if body is not None:
        request.add_header("Content-Type", "application/json")
        request.data = json.dumps(body).encode()
    try:
        with urllib.request.urlopen(request) as answer:
            return answer.read().decode()
    except urllib.error.HTTPError as error:
        problem = json.load(error)
        raise SystemExit(f"{method} {path}: {problem['detail']} {problem.get('errors', [])}")


# Submit: 202 and the job, stored before the answer.
job = json.loads(call("POST", "/api/v1/jobs", {"scenario": {"duration_s": 0.5}, "label": "from Python"}))

# Follow it until it ends (GET /api/v1/jobs/{id}/events streams the same as SSE).
while job["status"] in ("queued", "running"):
    time.sleep(0.2)
    job = json.loads(call("GET", f"/api/v1/jobs/{job['id']}"))
print("job", job["id"], job["status"])

# Load its frequency (and time_s, always there) as CSV (pandas.read_csv(io.StringIO(text)) works too).
text = call("GET", f"/api/v1/jobs/{job['id']}/trace.csv?channels=frequency_hz")
rows = list(csv.DictReader(io.StringIO(text)))
frequency = [float(row["frequency_hz"]) for row in rows]
print("rows", len(rows))
print("frequency_hz", min(frequency), max(frequency))
