//! The OpenAPI 3.1 description of the API, served at `GET /api/openapi.json`.
//!
//! Written by hand next to the route table ([`super::ROUTES`]); a test checks that every
//! route there has an operation here, and that every operation here is routed.

use std::sync::OnceLock;

use serde_json::{Value, json};

fn problem_responses(codes: &[u16]) -> Value {
    let mut m = serde_json::Map::new();
    for &c in codes {
        let description = match c {
            400 => "Malformed JSON",
            404 => "Unknown id or route",
            413 => "Request body too large",
            415 => "Missing `Content-Type: application/json`",
            422 => "Invalid values; `field` names the JSON path",
            409 => "The job is in the wrong state for this (not finished yet)",
            429 => "Too many jobs queued or running",
            500 => "Internal fault of the server (never caused by input)",
            503 => "Busy (no CPU slot in time) or the request time limit passed",
            _ => "Error",
        };
        m.insert(
            c.to_string(),
            json!({ "description": description,
                    "content": { "application/problem+json": { "schema": { "$ref": "#/components/schemas/Problem" } } } }),
        );
    }
    Value::Object(m)
}

fn with_errors(ok: Value, codes: &[u16]) -> Value {
    let mut r = problem_responses(codes);
    if let (Value::Object(m), Value::Object(ok)) = (&mut r, ok) {
        for (k, v) in ok {
            m.insert(k, v);
        }
    }
    r
}

fn json_ok(code: &str, description: &str, schema: &str) -> Value {
    json!({ code: { "description": description,
                    "content": { "application/json": { "schema": { "$ref": format!("#/components/schemas/{schema}") } } } } })
}

fn json_body(schema: &str, description: &str) -> Value {
    json!({ "required": true, "description": description,
            "content": { "application/json": { "schema": { "$ref": format!("#/components/schemas/{schema}") } } } })
}

const BODY_ERRORS: &[u16] = &[400, 413, 415, 422, 500, 503];

fn id_param(what: &str) -> Value {
    json!([{ "name": "id", "in": "path", "required": true, "description": format!("{what} id: 32 lower-case hex digits"),
             "schema": { "type": "string", "pattern": "^[0-9a-f]{32}$" } }])
}

fn paths() -> Value {
    let num = json!({ "type": "number" });
    let mut m = serde_json::Map::new();
    m.insert(
        "/api/health".into(),
        json!({ "get": {
            "operationId": "health", "summary": "Liveness, version, CPU slots in use, jobs and limits",
            "responses": json_ok("200", "The server is up", "Health") } }),
    );
    m.insert(
        "/api/examples".into(),
        json!({ "get": {
            "operationId": "examples", "summary": "The built-in example requests (presets of the web page)",
            "responses": { "200": { "description": "Examples", "content": { "application/json": {
                "schema": { "type": "array", "items": { "$ref": "#/components/schemas/Example" } } } } } } } }),
    );
    m.insert("/api/openapi.json".into(), json!({ "get": {
            "operationId": "openapi", "summary": "This document",
            "responses": { "200": { "description": "OpenAPI 3.1", "content": { "application/json": { "schema": { "type": "object" } } } } } } }));
    m.insert("/api/check".into(), json!({ "post": {
            "operationId": "check", "summary": "Validate a plant and check assumptions A1–A5 and the matching condition",
            "description": "The body is `{\"plant\": {...}}`; any other member (a whole design or simulation request) is ignored.",
            "requestBody": json_body("CheckRequest", "A plant, or any request containing one"),
            "responses": with_errors(json_ok("200", "Every assumption with its margin", "CheckResponse"), BODY_ERRORS) } }));
    m.insert("/api/design".into(), json!({ "post": {
            "operationId": "design", "summary": "Compute the full design: surface, observer, bounds, gains, LMI certificates, verdict",
            "description": "A design that is computed but not valid is still 200 with `valid: false` and every failed condition in `reasons`.",
            "requestBody": json_body("DesignRequest", "The design request"),
            "responses": with_errors(json_ok("200", "The design report", "DesignReport"), BODY_ERRORS) } }));
    m.insert("/api/surfaces".into(), json!({ "post": {
            "operationId": "surfaces", "summary": "The Pareto set of output surfaces (observer rate, damping of the sliding motion, ‖F‖), each designed in full",
            "requestBody": json_body("SurfacesRequest", "The design request; its surface section is replaced by each candidate's F"),
            "responses": with_errors(json_ok("200", "The set", "SurfaceSet"), BODY_ERRORS) } }));
    m.insert("/api/lmi".into(), json!({ "post": {
            "operationId": "lmi", "summary": "Solve one named LMI criterion on given matrices, with an independent certificate check",
            "requestBody": json_body("LmiRequest", "A criterion and its data"),
            "responses": with_errors(json!({ "200": { "description": "An LmiResult (criteria delay_independent, observer_17, delay_dependent, sliding_lk, sliding_37) or a DelayBoundResult (max_delay_jensen, max_delay_wirtinger)",
                "content": { "application/json": { "schema": { "oneOf": [
                    { "$ref": "#/components/schemas/LmiResult" }, { "$ref": "#/components/schemas/DelayBoundResult" } ] } } } } }), BODY_ERRORS) } }));
    m.insert("/api/delay".into(), json!({ "post": {
            "operationId": "delay", "summary": "Delay chart of x' = A x + Ad x(t − d(t)): the exact stability map beside every criterion's certified intervals",
            "description": "For tau_d = 0 the exact stable intervals come from the imaginary-axis crossings; `certified` has one entry per criterion (jensen_constant_delay, wirtinger_constant_delay, jensen_rcc_time_varying_delay, wirtinger_rcc_time_varying_delay; the two time-varying ones only when tau_d > 0 or \"unknown\"). `h_max` means every delay in [0, h_max]; intervals away from 0 are listed in `intervals`.",
            "requestBody": json_body("DelayRequest", "A, Ad, the delay rate and the range"),
            "responses": with_errors(json_ok("200", "The delay chart", "DelayChart"), BODY_ERRORS) } }));
    for (format, language, media, solver) in [
        ("cvxpy", "Python (numpy, CVXPY, Clarabel)", "text/x-python", "Clarabel through CVXPY"),
        ("yalmip", "MATLAB/Octave (YALMIP)", "text/x-matlab", "YALMIP's SDP solver"),
    ] {
        m.insert(format!("/api/export/{format}"), json!({ "post": {
            "operationId": format!("export_{format}"),
            "summary": format!("Every LMI of the design as a stand-alone {language} script a reviewer can re-run"),
            "description": format!("Designs (never from the cache), then writes every LMI the design result reports — the observer (17), (37) at the chosen φ2d, the LK condition (38) and every delay-dependent criterion at its h — with the studio's data, equilibration and margin program (SPEC §7), solved with {solver}. The script prints a comparison with the studio's verdicts and, as its last line, one JSON object mapping each criterion (`observer_lmi_17_corrected`, `sliding_paper_37_corrected`, `sliding_lk_delay_independent`, and `observer.delay_chart.<criterion>`, `sliding.delay_chart.<criterion>`, `sliding.delay_dependent.<criterion>`) to `{{feasible, margin}}`. `keep` is ignored."),
            "requestBody": json_body("DesignRequest", "The design request"),
            "responses": with_errors(json!({ "200": { "description": "The script (served as an attachment)",
                "headers": { "Content-Disposition": { "schema": { "type": "string" } } },
                "content": { media: { "schema": { "type": "string" } } } } }), BODY_ERRORS) } }));
    }
    m.insert("/api/simulate".into(), json!({ "post": {
            "operationId": "simulate", "summary": "Design and simulate a small batch synchronously; writes a Rerun recording",
            "description": "Limited to `limits.max_sync_runs` runs and `limits.max_sync_steps` integration steps (see /api/health); larger batches get 422 and belong in POST /api/jobs.",
            "requestBody": json_body("SimulateRequest", "A design request with a `simulation` section"),
            "responses": with_errors(json_ok("200", "Summary, per-run metrics, decimated traces, recording URL", "SimulationResult"), BODY_ERRORS) } }));
    m.insert("/api/jobs".into(), json!({ "post": {
            "operationId": "createJob", "summary": "Submit a (large) simulation batch as a background job",
            "description": "The request is validated before the job is created (422 otherwise). Poll GET /api/jobs/{id} or stream GET /api/jobs/{id}/events.",
            "requestBody": json_body("SimulateRequest", "A design request with a `simulation` section"),
            "responses": with_errors(json!({ "202": { "description": "Accepted; `Location` is the status URL",
                "headers": { "Location": { "schema": { "type": "string" } } },
                "content": { "application/json": { "schema": { "$ref": "#/components/schemas/JobCreated" } } },
                "links": {
                    "status": { "operationId": "jobStatus", "parameters": { "id": "$response.body#/id" },
                        "description": "The job's state, progress and (once finished) result" },
                    "events": { "operationId": "jobEvents", "parameters": { "id": "$response.body#/id" },
                        "description": "Its progress as server-sent events" },
                    "restart": { "operationId": "restartJob", "parameters": { "id": "$response.body#/id" },
                        "description": "Run its stored request again once it has finished" } } } }),
                &[400, 413, 415, 422, 429, 500, 503]) } }));
    m.insert(
        "/api/jobs/{id}".into(),
        json!({ "get": {
            "operationId": "jobStatus", "summary": "State, progress fraction and (once finished) result of a job",
            "parameters": id_param("Job"),
            "responses": with_errors(json_ok("200", "The job", "JobStatus"), &[404]) } }),
    );
    m.insert("/api/jobs/{id}/events".into(), json!({ "get": {
            "operationId": "jobEvents", "summary": "Server-sent events: `progress` events in order, then one `done` or `failed` event",
            "description": "Each event has an increasing `id:`. `progress` data is a ProgressEvent; the final `done`/`failed` data is the JobStatus (with `result` or `error`). The stream then ends.",
            "parameters": id_param("Job"),
            "responses": with_errors(json!({ "200": { "description": "An event stream",
                "content": { "text/event-stream": { "schema": { "type": "string" } } } } }), &[404]) } }));
    m.insert("/api/jobs/{id}/restart".into(), json!({ "post": {
            "operationId": "restartJob", "summary": "Run a finished (or interrupted) job's stored request again, as a new job",
            "description": "Jobs survive a restart in DATA_DIR/studio.db; one still queued or running when the studio stopped comes back failed (\"interrupted by a restart\") and is rerun with this call.",
            "parameters": id_param("Job"),
            "responses": with_errors(json!({ "202": { "description": "The new job",
                "content": { "application/json": { "schema": { "$ref": "#/components/schemas/JobCreated" } } } } }), &[404, 409, 422, 429]) } }));
    m.insert("/api/history".into(), json!({ "get": {
            "operationId": "history", "summary": "Kept designs and jobs, newest first",
            "parameters": [
                { "name": "kind", "in": "query", "required": false, "schema": { "enum": ["job", "design"] } },
                { "name": "limit", "in": "query", "required": false, "schema": { "type": "integer", "minimum": 1, "maximum": 500, "default": 50 } },
                { "name": "before", "in": "query", "required": false, "schema": { "type": "number" }, "description": "created_at bound (exclusive): next_before of the previous page" } ],
            "responses": with_errors(json!({ "200": { "description": "{items: [{id, kind, name, created_at, state, valid, summary}], next_before}",
                "content": { "application/json": { "schema": { "type": "object", "required": ["items", "next_before"], "properties": {
                    "items": { "type": "array", "items": { "type": "object", "required": ["id", "kind", "created_at", "state"], "properties": {
                        "id": { "type": "string" }, "kind": { "enum": ["job", "design"] }, "name": { "type": ["string", "null"] },
                        "created_at": num, "state": { "type": "string" }, "valid": { "type": ["boolean", "null"] }, "summary": {} } } },
                    "next_before": { "type": ["number", "null"] } } } } } } }), &[422]) } }));
    m.insert("/api/history/{id}".into(), json!({
        "get": { "operationId": "historyItem", "summary": "One kept design or job: its request and result (or error)",
            "parameters": id_param("Item"),
            "responses": with_errors(json!({ "200": { "description": "{id, kind, name, created_at, state, valid, summary, request, result?, error?}",
                "content": { "application/json": { "schema": { "type": "object", "additionalProperties": true } } } } }), &[404]) },
        "delete": { "operationId": "deleteHistoryItem", "summary": "Delete a kept design or a finished job, and its recording",
            "parameters": id_param("Item"),
            "responses": with_errors(json!({ "200": { "description": "{deleted, recording_deleted}",
                "content": { "application/json": { "schema": { "type": "object", "properties": { "deleted": { "type": "string" }, "recording_deleted": { "type": "boolean" } } } } } } }), &[404, 409]) } }));
    m.insert("/api/recordings/{id}".into(), json!({ "get": {
            "operationId": "recording", "summary": "Download a Rerun recording (.rrd, for the Rerun viewer 0.36)",
            "parameters": id_param("Recording"),
            "responses": with_errors(json!({ "200": { "description": "The .rrd file, as an attachment",
                "headers": { "Content-Disposition": { "schema": { "type": "string" } } },
                "content": { "application/octet-stream": { "schema": { "type": "string", "contentMediaType": "application/octet-stream" } } } } }), &[404]) } }));
    Value::Object(m)
}

fn schemas() -> Value {
    let num = json!({ "type": "number" });
    let pos = json!({ "type": "number", "exclusiveMinimum": 0 });
    let opt_num = json!({ "type": ["number", "null"] });
    let matrix_ref = json!({ "$ref": "#/components/schemas/Matrix" });
    let mut m = serde_json::Map::new();
    m.insert("Problem".into(), json!({ "type": "object", "description": "RFC 9457 problem details",
            "required": ["type", "title", "status", "detail"],
            "properties": {
                "type": { "type": "string", "description": "urn:ftsmc-studio:problem:{malformed-json|payload-too-large|unsupported-media-type|invalid-value|not-found|method-not-allowed|too-many-jobs|busy|timeout|internal|cluster}" },
                "title": { "type": "string" }, "status": { "type": "integer" }, "detail": { "type": "string" },
                "field": { "type": "string", "description": "JSON path of the offending field, e.g. plant.B" } } }));
    m.insert("Matrix".into(), json!({ "description": "Nested row-major arrays, a MATLAB-style literal such as \"[0 1; -2 -3]\", or a number (1×1)",
            "oneOf": [ { "type": "array", "items": { "type": "array", "items": { "type": "number" } } },
                       { "type": "string" }, { "type": "number" } ] }));
    m.insert("Delay".into(), json!({ "type": "object", "required": ["max"], "additionalProperties": false, "properties": {
            "max": { "type": "number", "description": "d̄ > 0, the largest delay (s)" },
            "rate_bound": { "type": "number", "default": 0, "description": "τD ∈ [0, 1): |d'(t)| ≤ τD; 0 = constant delay" } } }));
    m.insert("Plant".into(), json!({ "type": "object", "required": ["A", "Ad", "B", "C", "delay"], "additionalProperties": false, "properties": {
            "A": matrix_ref, "Ad": matrix_ref, "B": matrix_ref, "C": matrix_ref,
            "D": matrix_ref, "E": matrix_ref, "Dd": matrix_ref, "Ed": matrix_ref,
            "k_xi": { "type": "number", "default": 0 }, "k_m": { "type": "number", "default": 0 },
            "delay": { "$ref": "#/components/schemas/Delay" } } }));
    m.insert("Surface".into(), json!({ "description": "Sliding-surface route (default output)", "oneOf": [
            { "type": "object", "required": ["route"], "properties": { "route": { "const": "output" },
                "objective": { "enum": ["balanced", "observer_rate", "spectral_abscissa"], "default": "balanced", "description": "balanced: the documented rule on the front of (observer rate, damping, ‖F‖); observer_rate, spectral_abscissa: the single objectives" }, "restarts": { "type": "integer", "default": 4, "maximum": 64 },
                "seed": { "type": "integer", "default": 1 } } },
            { "type": "object", "required": ["route", "eigenvalues"], "properties": { "route": { "const": "eigenstructure" },
                "eigenvalues": { "type": "array", "description": "n − m values; complex ones as [re, im], conjugate pairs complete",
                    "items": { "oneOf": [ { "type": "number" }, { "type": "array", "items": { "type": "number" }, "minItems": 2, "maxItems": 2 } ] } } } },
            { "type": "object", "required": ["route", "F"], "properties": { "route": { "const": "given" }, "F": matrix_ref } } ] }));
    m.insert("Constants".into(), json!({ "type": "object", "additionalProperties": false, "properties": {
            "alpha": { "type": "number", "default": 0.5, "exclusiveMinimum": 0 }, "beta": { "type": "number", "default": 1.2, "minimum": 1 },
            "epsilon": { "type": "number", "default": 1.5, "minimum": 1 }, "mu1": { "type": "number", "default": 1.1, "minimum": 1 },
            "mu2": { "type": "number", "default": 1.1, "minimum": 1 }, "gamma": { "type": "number", "default": 10, "exclusiveMinimum": 0 },
            "e0": { "type": "number", "default": 1, "minimum": 0 }, "margin": { "type": "number", "default": 0.2, "exclusiveMinimum": 0 } } }));
    m.insert("Options".into(), json!({ "type": "object", "additionalProperties": false, "properties": {
            "fc_tolerance": { "type": "number", "default": 1e-8 }, "lmi_margin_tol": { "type": "number", "default": 1e-8, "exclusiveMinimum": 0 },
            "lmi_max_iter": { "type": "integer", "default": 200, "minimum": 1, "maximum": 1000 }, "delay_chart": { "type": "boolean", "default": true },
            "lmi_solver": { "enum": ["ipm", "clarabel"], "default": "ipm", "description": "the solver of every LMI of the design" },
            "delay_dependent": { "type": "boolean", "default": true } } }));
    m.insert("DesignRequest".into(), json!({ "type": "object", "required": ["plant"], "additionalProperties": false, "properties": {
            "name": { "type": "string" }, "plant": { "$ref": "#/components/schemas/Plant" },
            "surface": { "$ref": "#/components/schemas/Surface" }, "constants": { "$ref": "#/components/schemas/Constants" },
            "case": { "enum": ["auto", "matched", "mismatched"], "default": "auto" },
            "gain_rule": { "enum": ["derived", "paper"], "default": "derived" },
            "options": { "$ref": "#/components/schemas/Options" },
            "simulation": { "description": "Ignored by /api/design and /api/check; required by /api/simulate and /api/jobs", "$ref": "#/components/schemas/Simulation" },
            "keep": { "type": "boolean", "default": false, "description": "POST /api/design: keep the request and its report in the history (the response then has design_id); jobs are always kept; 422 on /api/surfaces" } } }));
    m.insert("SurfacesRequest".into(), json!({ "allOf": [ { "$ref": "#/components/schemas/DesignRequest" },
            { "type": "object", "properties": { "keep": { "const": false, "description": "a set of surfaces is not kept (keep a design with POST /api/design)" } } } ] }));
    m.insert("CheckRequest".into(), json!({ "type": "object", "required": ["plant"], "properties": { "plant": { "$ref": "#/components/schemas/Plant" } } }));
    m.insert("AssumptionCheck".into(), json!({ "type": "object", "required": ["id", "ok", "detail"], "properties": {
            "id": { "type": "string" }, "ok": { "type": "boolean" }, "detail": { "type": "string" }, "margin": opt_num } }));
    m.insert("Dims".into(), json!({ "type": "object", "properties": { "n": { "type": "integer" }, "m": { "type": "integer" }, "p": { "type": "integer" } } }));
    m.insert(
        "CheckResponse".into(),
        json!({ "type": "object", "properties": {
            "dims": { "$ref": "#/components/schemas/Dims" },
            "delay": { "type": "object", "properties": { "max_secs": num, "rate_bound": num } },
            "assumptions": { "type": "array", "items": { "$ref": "#/components/schemas/AssumptionCheck" } },
            "all_hold": { "type": "boolean" }, "matching_residual_d": num, "matching_residual_dd": num,
            "case": { "enum": ["matched", "mismatched"] } } }),
    );
    m.insert("LmiResult".into(), json!({ "type": "object", "description": "One LMI criterion: solver outcome, margin t*, independent certificate check",
            "required": ["criterion", "status", "feasible", "decided", "certificate_agrees"],
            "properties": {
                "cached": { "type": "boolean", "description": "top level of a /api/design, /api/surfaces, /api/lmi or /api/delay response: true when it was served from the response cache (the measured *_ms times are then those of the first computation)" }, "criterion": { "type": "string" }, "status": { "type": "string", "description": "solved, almost_solved, …, feasible_point (stopped once the point certified feasibility: the margin is a lower bound), invalid_input" },
                "feasible": { "type": ["boolean", "null"], "description": "true: certified; false: decided infeasible; null: undecided (a solve stopped by a limit, reduced accuracy, or a disagreeing check)" },
                "decided": { "type": "boolean" },
                "solver": { "enum": ["ipm", "clarabel", null], "description": "the solver whose point is reported and checked; null when none ran" },
                "margin": { "type": ["number", "null"], "description": "t* of the equilibrated program: relative, the same in every unit system" },
                "margin_tol": opt_num, "certificate_max_eig": opt_num, "certificate_rounding": opt_num,
                "certificate_agrees": { "type": "boolean" },
                "checks": { "type": "array", "items": { "type": "object", "properties": { "name": { "type": "string" }, "kind": { "type": "string" }, "max_eig": opt_num, "rounding": opt_num } } },
                "variables": { "type": "object", "additionalProperties": true }, "iterations": { "type": "integer" }, "solve_ms": opt_num,
                "notes": { "type": "array", "items": { "type": "string" } }, "params": { "type": "object", "additionalProperties": { "type": "number" } } } }));
    m.insert("DelayBoundResult".into(), json!({ "type": "object", "description": "Largest delay a criterion certifies, by bisection",
            "required": ["criterion", "h_max", "certified", "result"], "properties": {
            "cached": { "type": "boolean", "description": "top level of a /api/design, /api/surfaces, /api/lmi or /api/delay response: true when it was served from the response cache (the measured *_ms times are then those of the first computation)" }, "criterion": { "type": "string" }, "h_max": num, "certified": { "type": "boolean" }, "hit_cap": { "type": "boolean" },
            "first_uncertified": opt_num,
            "certified_intervals": { "type": "array", "description": "every certified interval in [0, d_cap]; h_max means [0, h_max] only", "items": { "type": "array", "items": num, "minItems": 2, "maxItems": 2 } },
            "tol_secs": num, "d_cap": num, "tau_d": opt_num, "rate_unknown": { "type": "boolean" }, "solves": { "type": "integer" },
            "undecided_solves": { "type": "integer", "description": "solves that were undecided; counted as not certified" },
            "result": { "$ref": "#/components/schemas/LmiResult" }, "notes": { "type": "array", "items": { "type": "string" } } } }));
    m.insert("DelayRequest".into(), json!({ "type": "object", "required": ["A", "Ad"], "additionalProperties": false, "properties": {
            "A": matrix_ref, "Ad": matrix_ref,
            "tau_d": { "oneOf": [ { "type": "number", "minimum": 0, "exclusiveMaximum": 1 }, { "const": "unknown" } ], "default": 0 },
            "d_cap": { "type": "number", "exclusiveMinimum": 0, "default": 10 },
            "tol_secs": { "type": "number", "exclusiveMinimum": 0, "default": 0.001 },
            "grid": { "oneOf": [ { "type": "integer", "minimum": 2, "maximum": 400 }, { "type": "null" } ], "default": 40 },
            "settings": { "oneOf": [ { "$ref": "#/components/schemas/LmiSettings" }, { "type": "null" } ] } } }));
    m.insert("CertifiedIntervals".into(), json!({ "type": "object", "additionalProperties": false, "required": ["criterion", "intervals", "h_max", "hit_cap", "solves", "solve_ms", "result"], "properties": {
            "criterion": { "type": "string" }, "claim": { "enum": ["up_to", "exactly"] },
            "intervals": { "type": "array", "items": { "type": "array", "items": num, "minItems": 2, "maxItems": 2 } },
            "h_max": num, "hit_cap": { "type": "boolean" }, "first_uncertified": { "type": ["number", "null"], "description": "the uncertified end of the bracket above the last interval (null when it reaches the cap or nothing is certified)" },
            "d_cap": num, "tol_secs": num, "grid": { "type": "integer" }, "spacing_secs": num,
            "solves": { "type": "integer" }, "undecided_solves": { "type": "integer" }, "solve_ms": num, "search_ms": num,
            "skipped": { "type": "integer", "description": "delays not solved: the exact map calls them unstable, so no sound criterion certifies them" },
            "reused": { "type": "integer", "description": "delays certified without a solve by the variables of another tested delay, checked independently at their own data (not counted in solves)" },
            "result": { "$ref": "#/components/schemas/LmiResult" }, "notes": { "type": "array", "items": { "type": "string" } } } }));
    m.insert("DelayChart".into(), json!({ "type": "object", "required": ["tau_d", "exact", "certified"], "properties": {
            "cached": { "type": "boolean", "description": "top level of a /api/design, /api/surfaces, /api/lmi or /api/delay response: true when it was served from the response cache (the measured *_ms times are then those of the first computation)" }, "tau_d": { "oneOf": [ num, { "const": "unknown" } ] }, "d_cap": num, "tol_secs": num,
            "exact": { "type": "object", "required": ["applies"], "properties": {
                "applies": { "type": "boolean" }, "reason": { "type": "string" },
                "stable_intervals": { "type": "array", "items": { "type": "array", "items": { "type": ["number", "null"] }, "minItems": 2, "maxItems": 2 } },
                "crossings": { "type": "array", "items": { "type": "object", "properties": { "h": num, "omega": num,
                    "direction": { "enum": ["destabilizing", "stabilizing"] }, "d_re_dh": num } } },
                "unstable_roots_at_zero": { "type": "integer" } } },
            "certified": { "type": "array", "items": { "$ref": "#/components/schemas/CertifiedIntervals" } },
            "comparison": { "type": "array", "items": { "type": "object" } }, "chart_ms": num,
            "notes": { "type": "array", "items": { "type": "string" } } } }));
    m.insert("LmiSettings".into(), json!({ "type": "object", "description": "Optional solver settings (all have defaults)", "properties": {
            "margin_tol": pos, "scalar_bound": pos, "free_bound": pos, "max_iter": { "type": "integer", "minimum": 1, "maximum": 1000 },
            "time_limit_secs": { "type": "number", "exclusiveMinimum": 0, "maximum": 60, "description": "Seconds per solve; `time_limit_s` is accepted as its former name" }, "solver_tol": pos,
            "phi2d_min": pos, "phi2d_max": pos, "phi2d_grid_points": { "type": "integer", "minimum": 1, "maximum": 200 },
            "phi2d_refine_iters": { "type": "integer", "minimum": 0, "maximum": 100 }, "verbose": { "type": "boolean" },
            "solver": { "enum": ["ipm", "clarabel"], "default": "ipm", "description": "the solver of the margin program: the studio's interior-point method on the Schur complement of the LMI structure (falls back to clarabel on a numerical failure) or clarabel" },
            "kkt_solver": { "enum": ["faer", "qdldl"], "default": "faer", "description": "clarabel's sparse LDLᵀ of the KKT systems (direct_solve_method), when clarabel solves" },
            "kkt_threads": { "type": "integer", "minimum": 0, "maximum": 256, "default": 1, "description": "threads inside one factorisation (0 = all cores); searches already run independent solves in parallel" },
            "stop_when_certified": { "type": "boolean", "default": false, "description": "stop the interior-point method once its point certifies feasibility (status feasible_point, the margin a lower bound on t*); infeasible and undecided verdicts are unchanged" } } }));
    m.insert("LmiRequest".into(), json!({ "oneOf": [
            { "type": "object", "additionalProperties": false, "required": ["criterion", "A", "Ad"], "description": "Delay-independent LK stability of x' = A x + Ad x(t − d(t))",
              "properties": { "criterion": { "const": "delay_independent" }, "A": matrix_ref, "Ad": matrix_ref,
                              "tau_d": { "type": "number", "default": 0, "minimum": 0, "exclusiveMaximum": 1 }, "settings": { "oneOf": [ { "$ref": "#/components/schemas/LmiSettings" }, { "type": "null" } ] } } },
            { "type": "object", "additionalProperties": false, "required": ["criterion", "J", "Jd"], "description": "Observer-error LMI (17), corrected",
              "properties": { "criterion": { "const": "observer_17" }, "J": matrix_ref, "Jd": matrix_ref,
                              "tau_d": { "type": "number", "default": 0, "minimum": 0, "exclusiveMaximum": 1 }, "settings": { "oneOf": [ { "$ref": "#/components/schemas/LmiSettings" }, { "type": "null" } ] } } },
            { "type": "object", "additionalProperties": false, "required": ["criterion", "A", "Ad", "h"], "description": "Delay-dependent Jensen criterion for delays up to h",
              "properties": { "criterion": { "const": "delay_dependent" }, "A": matrix_ref, "Ad": matrix_ref, "h": { "type": "number", "exclusiveMinimum": 0 },
                              "tau_d": { "type": "number", "default": 0, "minimum": 0, "exclusiveMaximum": 1 }, "settings": { "oneOf": [ { "$ref": "#/components/schemas/LmiSettings" }, { "type": "null" } ] } } },
            { "type": "object", "additionalProperties": false, "required": ["criterion", "A", "Ad"], "description": "Largest delay certified by the Jensen criterion",
              "properties": { "criterion": { "const": "max_delay_jensen" }, "A": matrix_ref, "Ad": matrix_ref,
                              "tau_d": { "type": "number", "default": 0, "minimum": 0, "exclusiveMaximum": 1 }, "tol_secs": { "type": "number", "default": 0.001, "exclusiveMinimum": 0 },
                              "d_cap": { "type": "number", "default": 10, "exclusiveMinimum": 0, "maximum": 10000 }, "settings": { "oneOf": [ { "$ref": "#/components/schemas/LmiSettings" }, { "type": "null" } ] } } },
            { "type": "object", "additionalProperties": false, "required": ["criterion", "A", "Ad"], "description": "Largest constant delay certified by the Wirtinger criterion",
              "properties": { "criterion": { "const": "max_delay_wirtinger" }, "A": matrix_ref, "Ad": matrix_ref,
                              "tol_secs": { "type": "number", "default": 0.001, "exclusiveMinimum": 0 }, "d_cap": { "type": "number", "default": 10, "exclusiveMinimum": 0, "maximum": 10000 },
                              "settings": { "oneOf": [ { "$ref": "#/components/schemas/LmiSettings" }, { "type": "null" } ] } } },
            { "type": "object", "additionalProperties": false, "required": ["criterion", "A", "Ad"], "description": "The design's delay-independent LK condition (38) for z' = (A + DΣE) z + (Ad + DdΣdEd) z(t − d(t)); D, E and Dd, Ed each both or neither",
              "properties": { "criterion": { "const": "sliding_lk" }, "A": matrix_ref, "Ad": matrix_ref, "D": matrix_ref, "E": matrix_ref,
                              "Dd": matrix_ref, "Ed": matrix_ref, "tau_d": { "type": "number", "default": 0, "minimum": 0, "exclusiveMaximum": 1 },
                              "settings": { "oneOf": [ { "$ref": "#/components/schemas/LmiSettings" }, { "type": "null" } ] } } },
            { "type": "object", "additionalProperties": false, "required": ["criterion", "A", "Ad"], "description": "The paper's LMI (37), corrected, with the φ2d search",
              "properties": { "criterion": { "const": "sliding_37" }, "A": matrix_ref, "Ad": matrix_ref, "D": matrix_ref, "E": matrix_ref,
                              "Dd": matrix_ref, "Ed": matrix_ref, "mu1": { "type": "number", "default": 1.1, "exclusiveMinimum": 1 },
                              "mu2": { "type": "number", "default": 1.1, "exclusiveMinimum": 1 },
                              "settings": { "oneOf": [ { "$ref": "#/components/schemas/LmiSettings" }, { "type": "null" } ] } } } ],
            "discriminator": { "propertyName": "criterion" } }));
    m.insert("SurfaceSet".into(), json!({ "type": "object", "required": ["candidates", "chosen", "objectives", "evaluations"], "properties": {
            "cached": { "type": "boolean" },
            "candidates": { "type": "array", "items": { "type": "object", "required": ["F", "S", "eig_J", "observer_rate", "min_damping", "f_norm", "gain_max", "gains", "certified_delay", "valid", "reasons", "on_box"], "properties": {
                "F": { "$ref": "#/components/schemas/Matrix" }, "S": { "$ref": "#/components/schemas/Matrix" }, "K": { "$ref": "#/components/schemas/Matrix" },
                "eig_J": { "type": "array", "items": { "type": "object", "properties": { "re": num, "im": num } } },
                "observer_rate": opt_num, "lambda_max": num, "k_transient": opt_num, "min_damping": num, "f_norm": num, "gain_max": num,
                "gains": { "type": "array", "items": num, "minItems": 4, "maxItems": 4, "description": "[k1, k2, k3, k4]" },
                "certified_delay": opt_num, "certified_delay_at_cap": { "type": "boolean" }, "valid": { "type": "boolean" }, "reasons": { "type": "array", "items": { "type": "string" } }, "on_box": { "type": "boolean" } } } },
            "chosen": { "type": ["integer", "null"] }, "rule": { "type": "string" },
            "objectives": { "type": "array", "items": { "type": "string" } }, "evaluations": { "type": "integer" }, "k_box": num, "search_ms": num,
            "notes": { "type": "array", "items": { "type": "string" } } } }));
    m.insert("DesignReport".into(), json!({ "type": "object", "additionalProperties": true, "description": "The full design (see the README for every member)",
            "properties": {
                "cached": { "type": "boolean", "description": "top level of a /api/design, /api/surfaces, /api/lmi or /api/delay response: true when it was served from the response cache (the measured *_ms times are then those of the first computation)" }, "name": { "type": "string" }, "dims": { "$ref": "#/components/schemas/Dims" },
                "assumptions": { "type": "array", "items": { "$ref": "#/components/schemas/AssumptionCheck" } },
                "case": { "type": "object" }, "surface": { "type": "object" }, "observer": { "type": "object" },
                "gains": { "type": "object", "description": "k1…k4 with bounds_derived, bounds_paper and their difference" },
                "gain_norms": { "type": "object" },
                "sliding": { "type": "object", "properties": { "paper": { "$ref": "#/components/schemas/LmiResult" },
                    "lk_delay_independent": { "$ref": "#/components/schemas/LmiResult" },
                    "delay_dependent": { "$ref": "#/components/schemas/DelayBoundResult" } } },
                "reaching_time_bound": { "type": "object" },
                "controller": { "type": "object", "description": "what the simulator runs besides surface (F, S, Wg, J, Jd) and observer (WgAB, WgAdB)",
                    "required": ["case", "k1", "k2", "k3", "k4", "alpha", "eta"], "additionalProperties": false, "properties": {
                    "case": { "enum": ["matched", "mismatched"] }, "k1": num, "k2": num, "k3": num, "k4": num, "alpha": num,
                    "eta": { "type": ["object", "null"], "description": "η dynamics (18)/(27); null without a finite k", "properties": {
                        "lambda": num, "k": num, "eta0": num, "forcing_const": num, "forcing_sigma": num, "forcing_sigma_d": num } } } },
                "constants": { "$ref": "#/components/schemas/Constants" },
                "valid": { "type": "boolean" },
                "verdict": { "enum": ["valid", "invalid", "undecided"], "description": "undecided: every failed condition is an LMI that was not decided (a solve stopped by a limit)" },
                "reasons": { "type": "array", "items": { "type": "object", "properties": { "id": { "type": "string" }, "detail": { "type": "string" }, "margin": opt_num, "undecided": { "type": "boolean" } } } },
                "warnings": { "type": "array", "items": { "type": "string" } } } }));
    m.insert("Simulation".into(), json!({ "type": "object", "description": "The simulation section (see the README for every field and default)",
            "required": ["horizon", "step", "history"], "additionalProperties": false, "properties": {
                "horizon": { "type": "number", "exclusiveMinimum": 0, "description": "T (s)" }, "step": { "type": "number", "exclusiveMinimum": 0, "description": "RK4 step h (s)" },
                "controller": { "enum": ["ftsmc", "none"] },
                "history": { "type": "object", "additionalProperties": false, "properties": {
                    "x0": { "type": "array", "items": { "type": "number" } },
                    "samples": { "type": "array", "items": { "type": "array", "items": { "type": "number" } } } } },
                "delta": { "type": "number", "minimum": 0 }, "sample_period": { "type": "number", "exclusiveMinimum": 0 },
                "band": { "type": "number", "exclusiveMinimum": 0 }, "divergence_bound": { "type": "number", "exclusiveMinimum": 0 },
                "max_trace_points": { "type": "integer", "minimum": 2, "maximum": 1000000 }, "record_every": { "type": "integer", "minimum": 1 },
                "record_runs": { "type": "integer", "minimum": 0 }, "allow_invalid_design": { "type": "boolean" },
                "observer_guess": { "type": "array", "items": { "type": "number" } },
                "delay": { "description": "d(t); default constant d̄", "oneOf": [
                    { "type": "object", "required": ["kind", "d"], "additionalProperties": false,
                      "properties": { "kind": { "const": "constant" }, "d": { "type": "number", "minimum": 0 } } },
                    { "type": "object", "required": ["kind", "d0", "amplitude", "omega"], "additionalProperties": false,
                      "properties": { "kind": { "const": "sinusoidal" }, "d0": { "type": "number" }, "amplitude": { "type": "number" }, "omega": { "type": "number" } } } ] },
                "scenarios": { "type": "array", "items": { "type": "object", "additionalProperties": false, "properties": {
                    "name": { "type": "string" },
                    "uncertainty": { "enum": ["none", "sinusoidal", "random_constant", "random_piecewise", "adversarial"] },
                    "delayed_uncertainty": { "enum": ["none", "sinusoidal", "random_constant", "random_piecewise", "adversarial"] },
                    "disturbance": { "enum": ["none", "sinusoidal", "random", "adversarial"] },
                    "seed": { "type": "integer", "minimum": 0 }, "omega": { "type": "number", "minimum": 0 },
                    "switch_period": { "type": "number", "exclusiveMinimum": 0 } } } },
                "monte_carlo": { "type": "object", "required": ["runs"], "additionalProperties": false, "properties": {
                    "runs": { "type": "integer", "minimum": 1 }, "seed": { "type": "integer", "minimum": 0 }, "x0_spread": { "type": "number", "minimum": 0 } } } } }));
    m.insert("SimulateRequest".into(), json!({ "allOf": [ { "$ref": "#/components/schemas/DesignRequest" },
            { "type": "object", "required": ["simulation"], "properties": { "simulation": { "$ref": "#/components/schemas/Simulation" } } } ] }));
    m.insert("SimulationResult".into(), json!({ "type": "object", "additionalProperties": true, "properties": {
            "theory_note": { "type": ["string", "null"], "description": "one sentence when any run is outside the theory, and why (null when every run is covered)" },
            "design": { "$ref": "#/components/schemas/DesignReport" },
            "runs": { "type": "array", "items": { "$ref": "#/components/schemas/Run" } },
            "summary": { "$ref": "#/components/schemas/SimulationSummary" },
            "settings": { "type": "object", "additionalProperties": true },
            "warnings": { "type": "array", "items": { "type": "string" } },
            "recording": { "type": "string", "description": "Download URL /api/recordings/{id}" },
            "recording_id": { "type": "string" },
            "recording_signed_url": { "type": "string", "description": "with a token in force: a signed link to the recording's /api/recordings/{id}.rrd, valid 15 minutes, that needs no token (absent on an open studio)" },
            "viewer_signed_url": { "type": "string", "description": "with a token in force: a signed link to the web viewer's page /viewer/ (append &url=<absolute recording URL>)" } } }));
    m.insert("AssumptionViolation".into(), json!({ "type": "object", "required": ["assumption", "assumed", "observed", "first_t"],
            "description": "A run breaking one of the proofs' assumptions: e0 (‖e(0)‖ ≤ e0), beta (‖e(t − d)‖ ≤ β‖e(t)‖), epsilon (‖z(t − d)‖ ≤ ε‖z(t)‖), gamma (‖z‖ ≤ γ, Case 2)",
            "properties": { "assumption": { "enum": ["beta", "epsilon", "gamma", "e0"] }, "assumed": num, "observed": num,
                "first_t": { "type": "number", "description": "first step point past the assumed value (s)" } } }));
    m.insert("Run".into(), json!({ "type": "object", "additionalProperties": true,
            "required": ["index", "scenario", "metrics", "final_state", "diverged", "outside_theory", "outside_theory_reasons", "assumption_violations", "traces"],
            "properties": { "index": { "type": "integer" }, "scenario": { "type": "object", "additionalProperties": true },
                "metrics": { "type": "object", "additionalProperties": true }, "final_state": { "type": "object", "additionalProperties": true },
                "diverged": { "type": "boolean" }, "diverged_at": { "type": ["number", "null"] }, "outside_theory": { "type": "boolean" },
                "outside_theory_reasons": { "type": "array", "items": { "type": "string" } },
                "assumption_violations": { "type": "array", "items": { "$ref": "#/components/schemas/AssumptionViolation" } },
                "traces": { "type": "object", "description": "{stride, t, x, sigma, u, e_norm, eta}", "additionalProperties": true } } }));
    m.insert("SimulationSummary".into(), json!({ "type": "object", "additionalProperties": true,
            "required": ["runs", "diverged", "outside_theory", "reached_fraction", "metrics", "assumption_violations"],
            "properties": { "runs": { "type": "integer" }, "diverged": { "type": "integer" }, "outside_theory": { "type": "integer" },
                "reached_fraction": num, "reached_within_bound_fraction": { "type": ["number", "null"] },
                "metrics": { "type": "object", "additionalProperties": { "type": "object", "properties": { "min": num, "median": num, "max": num, "count": { "type": "integer" } } } },
                "e0_required": { "type": ["number", "null"] },
                "assumption_violations": { "type": "object", "required": ["e0", "beta", "epsilon", "gamma"], "description": "runs breaking each assumption",
                    "properties": { "e0": { "type": "integer" }, "beta": { "type": "integer" }, "epsilon": { "type": "integer" }, "gamma": { "type": "integer" } } } } }));
    m.insert("JobCreated".into(), json!({ "type": "object", "properties": { "id": { "type": "string" }, "state": { "type": "string" },
            "total_runs": { "type": "integer" }, "status_url": { "type": "string" }, "events_url": { "type": "string" } } }));
    m.insert("JobStatus".into(), json!({ "type": "object", "required": ["id", "state", "done_runs", "total_runs", "progress"], "properties": {
            "id": { "type": "string" }, "state": { "enum": ["queued", "running", "succeeded", "failed"] },
            "done_runs": { "type": "integer" }, "total_runs": { "type": "integer" }, "progress": { "type": "number", "minimum": 0, "maximum": 1 },
            "created_at": num, "elapsed_secs": num,
            "result": { "$ref": "#/components/schemas/SimulationResult" }, "error": { "$ref": "#/components/schemas/Problem" } } }));
    m.insert(
        "ProgressEvent".into(),
        json!({ "type": "object", "properties": { "state": { "type": "string" }, "done_runs": { "type": "integer" },
            "total_runs": { "type": "integer" }, "progress": num } }),
    );
    m.insert(
        "Example".into(),
        json!({ "type": "object", "properties": { "id": { "type": "string" }, "title": { "type": "string" },
            "request": { "$ref": "#/components/schemas/SimulateRequest" } } }),
    );
    m.insert("Health".into(), json!({ "type": "object", "properties": { "status": { "const": "ok" }, "version": { "type": "string" },
            "uptime_secs": num, "cpu_slots": { "type": "integer" }, "cpu_in_use": { "type": "integer" },
            "jobs": { "type": "object", "properties": { "queued": { "type": "integer" }, "running": { "type": "integer" } } },
            "cache": { "type": "object", "properties": { "entries": { "type": "integer" }, "bytes": { "type": "integer" }, "hits": { "type": "integer" }, "misses": { "type": "integer" } } },
            "limits": { "type": "object", "additionalProperties": { "type": "number" } } } }));
    Value::Object(m)
}

/// The OpenAPI document (built once).
pub fn document() -> &'static Value {
    static DOC: OnceLock<Value> = OnceLock::new();
    DOC.get_or_init(|| {
        json!({
            "openapi": "3.1.0",
            "info": {
                "title": "ftsmc-studio",
                "version": env!("CARGO_PKG_VERSION"),
                "description": "Design studio for finite-time sliding-mode controllers with a reduced-order observer for uncertain time-delay systems (Tsai & Nguyen). Errors are RFC 9457 application/problem+json. Beyond loopback every path needs a Bearer token (components.securitySchemes.bearer).",
                "license": { "name": "MIT OR Apache-2.0", "identifier": "MIT OR Apache-2.0" }
            },
            "servers": [ { "url": "/" } ],
            "paths": paths(),
            "components": {
                "schemas": schemas(),
                "securitySchemes": { "bearer": { "type": "http", "scheme": "bearer",
                    "description": "Needed on every path when the studio serves a non-loopback address or was given --token-file (README \"Sharing the studio\"): the full token for every method, the read token for GET only. Missing or wrong: 401 unauthorized; the read token on a write: 403 forbidden (both problem documents, decided before the body is read). A loopback studio without token files needs none. Signed links (events_url, recording_signed_url) carry ?expires=…&sig=… instead." } }
            },
            "security": [ { "bearer": [] }, {} ],
        })
    })
}
