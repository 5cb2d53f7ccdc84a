"""POST /v1/risk/batch and POST /v1/worlds over HTTP: statuses, bodies and the schema."""

from __future__ import annotations

from .conftest import client_with, lab_request


def batch_body(**extra) -> dict:
    body = lab_request()
    return {
        "world": {"obstacles": body["obstacles"], "grids": body["grids"]},
        "robot": body["robot"],
        "candidates": [{"id": f"w{w}", "controls": [[1.0, w]] * 20} for w in (0.0, 0.2)],
        "monte_carlo": {"samples": 500, "seed": 1},
        **extra,
    }


def test_a_stored_world_is_used_by_ref(client):
    body = batch_body()
    stored = client.post("/v1/worlds", json=body["world"])
    assert stored.status_code == 200
    ref = stored.json()["ref"]
    assert ref.startswith("sha256:") and stored.json()["grids"] == 1
    inline = client.post("/v1/risk/batch", json=body).json()
    by_ref = client.post("/v1/risk/batch", json={**body, "world": {"ref": ref}}).json()
    assert by_ref == inline
    assert [r["id"] for r in by_ref["results"]] == ["w0.0", "w0.2"]


def test_an_unknown_ref_is_404_naming_it(client):
    response = client.post("/v1/risk/batch", json=batch_body(world={"ref": "sha256:ab"}))
    assert response.status_code == 404
    item = response.json()["detail"][0]
    assert item["loc"] == ["body", "world", "ref"] and item["type"] == "world_not_found"
    assert "sha256:ab" in item["msg"]


def test_a_summary_is_small():
    response = client_with().post("/v1/risk/batch", json=batch_body(detail="summary"))
    assert response.status_code == 200
    result = response.json()["results"][0]
    assert set(result) == {"detail", "id", "trajectory", "peaks", "monte_carlo", "warnings"}
    assert [p["id"] for p in result["peaks"]] == ["o1", "map"]


def test_wire_errors_inside_the_world_name_the_field(client):
    body = batch_body()
    body["world"]["obstacles"][0]["shape"] = {"type": "circle", "radius": -1}
    response = client.post("/v1/risk/batch", json=body)
    assert response.status_code == 422
    assert response.json()["detail"][0]["loc"] == [
        "body",
        "world",
        "obstacles",
        0,
        "shape",
        "radius",
    ]


def test_too_many_candidates_is_413():
    response = client_with(max_candidates=1).post("/v1/risk/batch", json=batch_body())
    assert response.status_code == 413
    assert response.json()["detail"][0]["loc"] == ["body", "max_candidates"]


def test_operation_ids_and_error_statuses_are_in_the_schema(client):
    paths = client.get("/openapi.json").json()["paths"]
    assert paths["/v1/risk"]["post"]["operationId"] == "risk"
    assert paths["/v1/risk/batch"]["post"]["operationId"] == "risk_batch"
    assert paths["/v1/worlds"]["post"]["operationId"] == "put_world"
    assert {"404", "413", "422"} <= set(paths["/v1/risk/batch"]["post"]["responses"])
