"""Drives pdwlab through a client generated from its OpenAPI document:
submit a study, list and read it, claim its run as a worker, heartbeat,
release, and read a missing run's refusal. A documented check, not a CI
test:

    pip install openapi-python-client
    target/release/pdwlab serve --data /tmp/pyc --bind 127.0.0.1:8813 &
    curl -s http://127.0.0.1:8813/api/openapi.json > /tmp/openapi.json
    (cd /tmp && openapi-python-client generate --path openapi.json --meta none --overwrite)
    PYTHONPATH=/tmp python3 tools/openapi/use_generated_client.py http://127.0.0.1:8813 /tmp/pyc
"""
import sys
from pdwlab_client import AuthenticatedClient, Client
from pdwlab_client.api.service import health
from pdwlab_client.api.studies import create_study, get_study, list_studies
from pdwlab_client.api.runs import list_runs, get_run
from pdwlab_client.api.worker import claim, heartbeat, release
from pdwlab_client.models import SubmitStudy, ClaimRequest, Lease

base = sys.argv[1]; data = sys.argv[2]
submit_t = open(f"{data}/tokens/submit").read().strip()
worker_t = open(f"{data}/tokens/worker").read().strip()
anon = Client(base_url=base)
print("health:", health.sync(client=anon).status)
sub = AuthenticatedClient(base_url=base, token=submit_t)
toml = open(__import__("os").path.join(__import__("os").path.dirname(__file__), "..", "..", "experiments", "forward.toml")).read()
r = create_study.sync_detailed(client=sub, body=SubmitStudy(definition=toml, scale="smoke", conditions=["flat"], seeds=[1, 2]))
print("create:", r.status_code, r.parsed.study, r.parsed.runs)
studies = list_studies.sync(client=anon)
print("studies:", [(s.id, s.name, s.progress.queued) for s in studies])
d = get_study.sync(client=anon, id=r.parsed.study)
print("study:", d.name, d.condition_labels)
runs = list_runs.sync(client=anon, study=r.parsed.study)
print("runs:", [(x.id, x.status.value) for x in runs])
w = AuthenticatedClient(base_url=base, token=worker_t)
c = claim.sync(client=w, body=ClaimRequest(worker="generated-client"))
print("claim:", c.run, c.attempt, c.lease_seconds)
hb = heartbeat.sync(client=w, id=c.run, body=Lease(lease=c.lease))
print("heartbeat: cancelled =", hb.cancelled)
rel = release.sync(client=w, id=c.run, body=Lease(lease=c.lease))
print("release:", rel.status.value, rel.attempts)
bad = get_run.sync_detailed(client=anon, id=999)
print("missing run:", bad.status_code, bad.parsed.error)
