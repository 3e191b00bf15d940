"""REST conventions: ``ApiBlueprint`` routes declare their permission, their request and
response models (pydantic) and a summary in one place; that drives validation, JSON errors
and the OpenAPI 3.1 document, so an undocumented API route cannot exist."""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass, field
from typing import Any, Callable

from flask import Blueprint, Response, jsonify, request
from pydantic import BaseModel, ConfigDict, TypeAdapter, ValidationError

from ..auth.permissions import public as mark_public
from ..errors import DomainError, NotFound
from .security import SESSION_COOKIE
from ..auth.permissions import require


class ApiModel(BaseModel):
    """Base for request bodies: unknown fields are an error, not silently dropped."""

    model_config = ConfigDict(extra="forbid")


class ApiError(DomainError):
    """A REST error whose status the view states itself; services raise the typed errors of
    ``dashboard.errors`` instead."""

    def __init__(self, status: int, code: str, message: str, details: Any = None):
        super().__init__(message, code=code, details=details)
        self.status = status


def not_found(what: str) -> NotFound:
    return NotFound(f"{what} not found")


@dataclass
class Operation:
    method: str
    rule: str
    summary: str
    permission: str | None
    body: type[BaseModel] | None = None
    query: type[BaseModel] | None = None
    response: Any = None
    status: int = 200
    tags: list[str] = field(default_factory=list)
    description: str = ""
    errors: dict[int, str] = field(default_factory=dict)  # statuses this route answers beyond the usual

    def __post_init__(self):  # built once per route, not per request
        self.body_adapter = TypeAdapter(self.body) if self.body is not None else None
        self.response_adapter = TypeAdapter(self.response) if self.response is not None else None


def validation_details(exc: ValidationError) -> list[dict]:
    return [{"loc": list(e["loc"]), "msg": e["msg"], "type": e["type"]} for e in exc.errors()]


def _parse_body(adapter: TypeAdapter) -> Any:
    if not request.is_json:
        raise ApiError(415, "unsupported_media_type", "send the body as application/json")
    try:
        data = request.get_json(silent=True)
    except RecursionError:  # nested deeper than the JSON decoder goes ([[[[...]]]])
        data = None
    if data is None:
        raise ApiError(400, "malformed_json", "the request body is not valid JSON")
    try:
        return adapter.validate_python(data)
    except ValidationError as exc:
        raise ApiError(422, "invalid_body", "the request body is invalid", validation_details(exc)) from exc


def _parse_query(model: type[BaseModel]) -> BaseModel:
    try:
        return model.model_validate(request.args.to_dict())
    except ValidationError as exc:
        raise ApiError(422, "invalid_query", "the query parameters are invalid", validation_details(exc)) from exc


def _render(result: Any, op: Operation) -> Response:
    if isinstance(result, Response):
        return result
    status = op.status
    if isinstance(result, tuple):
        result, status = result
    if status == 204:
        return Response(status=204)
    if op.response is not None:  # validating the output keeps the OpenAPI document truthful
        adapter = op.response_adapter
        result = adapter.dump_python(adapter.validate_python(result), mode="json", by_alias=True)
    elif isinstance(result, BaseModel):
        result = result.model_dump(mode="json")
    resp = jsonify(result)
    resp.status_code = status
    return resp


class ApiBlueprint(Blueprint):
    def __init__(self, name: str, import_name: str, **kwargs):
        super().__init__(name, import_name, **kwargs)
        self.operations: list[Operation] = []

    def operation(self, method: str, rule: str, *, summary: str, permission: str | None = None,
                  public: bool = False, body=None, query=None, response=None, status: int = 200,
                  tags: list[str] | None = None, description: str = "",
                  errors: dict[int, str] | None = None) -> Callable:
        if (permission is None) == (not public):
            raise ValueError(f"{rule}: give exactly one of permission=... or public=True")
        op = Operation(method, rule, summary, permission, body, query, response, status,
                       tags or [self.name], description, errors or {})
        self.operations.append(op)

        def decorate(fn):
            @functools.wraps(fn)
            def view(**kwargs):
                if body is not None:
                    kwargs["body"] = _parse_body(op.body_adapter)
                if query is not None:
                    kwargs["query"] = _parse_query(query)
                return _render(fn(**kwargs), op)

            guarded = mark_public(view) if public else require(permission)(view)
            guarded._operation = op
            self.add_url_rule(rule, endpoint=f"{fn.__name__}", view_func=guarded, methods=[method])
            return fn

        return decorate

    def get(self, rule, **kw):
        return self.operation("GET", rule, **kw)

    def post(self, rule, **kw):
        return self.operation("POST", rule, **kw)

    def put(self, rule, **kw):
        return self.operation("PUT", rule, **kw)

    def patch(self, rule, **kw):
        return self.operation("PATCH", rule, **kw)

    def delete(self, rule, **kw):
        return self.operation("DELETE", rule, **kw)


# -- OpenAPI 3.1 ------------------------------------------------------------------------------

class ErrorBody(BaseModel):
    code: str
    message: str
    status: int
    details: Any = None


class ErrorResponse(BaseModel):
    error: ErrorBody


_CONVERTER = re.compile(r"<(?:(\w+)(?:\([^)]*\))?:)?(\w+)>")
_CONVERTER_TYPES = {"int": {"type": "integer"}, "float": {"type": "number"}}


def _schema(tp: Any, components: dict) -> dict:
    schema = TypeAdapter(tp).json_schema(ref_template="#/components/schemas/{model}", mode="serialization")
    components.update(schema.pop("$defs", {}))
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        components[tp.__name__] = schema
        return {"$ref": f"#/components/schemas/{tp.__name__}"}
    return schema


def openapi_document(app, title: str, version: str) -> dict:
    components: dict[str, Any] = {}
    error_ref = _schema(ErrorResponse, components)
    paths: dict[str, dict] = {}
    for rule in app.url_map.iter_rules():
        view = app.view_functions.get(rule.endpoint)
        op: Operation | None = getattr(view, "_operation", None)
        if op is None:
            continue
        params = []
        for conv, name in _CONVERTER.findall(rule.rule):
            params.append({"name": name, "in": "path", "required": True,
                           "schema": _CONVERTER_TYPES.get(conv, {"type": "string"})})
        path = _CONVERTER.sub(lambda m: "{" + m.group(2) + "}", rule.rule)
        entry: dict[str, Any] = {
            "operationId": rule.endpoint.replace(".", "_"),
            "summary": op.summary, "tags": op.tags,
            "responses": {},
        }
        if op.description:
            entry["description"] = op.description
        if op.query is not None:
            _schema(op.query, components)  # registers the model under components
            props = components[op.query.__name__].get("properties", {})
            required = set(components[op.query.__name__].get("required", []))
            params += [{"name": n, "in": "query", "required": n in required, "schema": s}
                       for n, s in props.items()]
        if params:
            entry["parameters"] = params
        if op.body is not None:
            entry["requestBody"] = {"required": True, "content": {"application/json": {"schema": _schema(op.body, components)}}}
        ok: dict[str, Any] = {"description": "success"}
        if op.response is not None and op.status != 204:
            ok["content"] = {"application/json": {"schema": _schema(op.response, components)}}
        entry["responses"][str(op.status)] = ok
        errors = {"400": "bad request", "422": "invalid input"} if (op.body or op.query) else {}
        if op.body:
            errors["415"] = "the body is not application/json"
        if "{" in path:
            errors["404"] = "not found"
        if op.permission:
            entry["security"] = [{"session": []}, {"bearer": []}]
            entry["x-permission"] = op.permission
            errors |= {"401": "not logged in, or a recent login is needed", "403": "permission missing"}
        else:
            entry["security"] = []
        errors["429"] = "too many requests (see docs/security.md for the limits)"
        errors |= {str(status): text for status, text in op.errors.items()}
        for code, text in sorted(errors.items()):
            entry["responses"][code] = {"description": text, "content": {"application/json": {"schema": error_ref}}}
        entry["responses"]["default"] = {"description": "another error, in the same shape (a package that "
                                         "is disabled answers 404)",
                                         "content": {"application/json": {"schema": error_ref}}}
        paths.setdefault(path, {})[op.method.lower()] = entry
    return {
        "openapi": "3.1.0",
        "info": {"title": title, "version": version},
        "paths": dict(sorted(paths.items())),
        "components": {
            "schemas": dict(sorted(components.items())),
            "securitySchemes": {
                "session": {"type": "apiKey", "in": "cookie", "name": SESSION_COOKIE,
                            "description": "Browser session; unsafe methods also need the X-CSRFToken header"},
                "bearer": {"type": "http", "scheme": "bearer", "description": "API token (dashboard tokens create)"},
            },
        },
    }


# -- rate limit ---------------------------------------------------------------------------------

def limit_per_principal(app, limiter, per_minute: Callable[[], int]) -> None:
    """One budget of REST requests per user (all their sessions and tokens together), per embed
    link, or per client address when anonymous, over every ApiBlueprint: a busy script slows
    down itself, not everyone else."""
    from flask_login import current_user

    def key() -> str:
        if getattr(current_user, "is_authenticated", False):
            return "principal:" + current_user.name
        return "address:" + (request.remote_addr or "")

    shared = limiter.shared_limit(lambda: f"{per_minute()}/minute", scope="rest", key_func=key)
    for blueprint in app.blueprints.values():
        if isinstance(blueprint, ApiBlueprint):
            shared(blueprint)
