"""A small LTI 1.3 platform for the tests, on its own loopback origin: its own RSA key pair and
JWKS, an OIDC authorization endpoint that answers a tool's login with a signed id_token (form
post), an OAuth 2 token endpoint that checks the tool's client assertion against the tool's
published JWKS, an AGS score endpoint, a deep-linking return endpoint, and a course page that
frames the tool. Built on PyJWT and cryptography; it validates what it receives."""

from __future__ import annotations

import html
import secrets
import threading
import time
import urllib.parse

import jwt
from cryptography.hazmat.primitives.asymmetric import rsa
from flask import Flask, abort, jsonify, request
from werkzeug.serving import make_server

from servers import free_port

LTI = "https://purl.imsglobal.org/spec/lti/claim/"
AGS = "https://purl.imsglobal.org/spec/lti-ags/claim/endpoint"
DL = "https://purl.imsglobal.org/spec/lti-dl/claim/deep_linking_settings"
SCORE_SCOPE = "https://purl.imsglobal.org/spec/lti-ags/scope/score"


STORAGE_FRAME = "lti-storage"
STORAGE_IFRAME = f'<iframe name="{STORAGE_FRAME}" src="/storage" hidden></iframe>'
STORAGE_PAGE = """<!doctype html><title>storage</title><script>
window.addEventListener("message", (ev) => {
  const d = ev.data || {};
  if (ev.origin !== "TOOL_ORIGIN" || !d.message_id) return;
  const reply = (extra) => ev.source.postMessage(
    Object.assign({subject: d.subject + ".response", message_id: d.message_id, key: d.key}, extra), ev.origin);
  if (d.subject === "lti.put_data") {
    localStorage.setItem("lti:" + d.key, d.value);
    reply({value: d.value});
  } else if (d.subject === "lti.get_data") {
    reply({value: localStorage.getItem("lti:" + d.key)});
  } else {
    reply({error: {code: "unsupported_subject", message: "not supported: " + d.subject}});
  }
});
</script>"""


class Platform:
    def __init__(self, client_id: str = "tool-1", deployment_id: str = "dep-1", hostname: str = "127.0.0.1"):
        self.port = free_port()  # it listens on 127.0.0.1; "localhost" names another site for a browser
        self.url = f"http://{hostname}:{self.port}"
        self.client_id, self.deployment_id = client_id, deployment_id
        self.key = rsa.generate_private_key(public_exponent=65537, key_size=2048)
        self.kid = "platform-key-1"
        self.tool_launch_url = self.tool_login_url = self.tool_jwks_url = ""
        self.overrides: dict = {}  # claims to change in the next id_tokens (negative tests)
        self.sign_key = None  # sign with another key than the published one (negative tests)
        self.scores: list[dict] = []
        self.deep_link_responses: list[dict] = []
        self.access_tokens: set[str] = set()
        self.issued: list[dict] = []  # every id_token's claims, newest last
        self.forged_fields: dict = {}  # a launch form /forged-form posts (someone else's)
        self.app = self._make_app()
        self.server = make_server("127.0.0.1", self.port, self.app, threaded=True)
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()

    def stop(self) -> None:
        self.server.shutdown()
        self.thread.join(5)

    # -- what the platform sends ---------------------------------------------------------------
    def claims_for(self, user: str, nonce: str, message_hint: str) -> dict:
        t = int(time.time())
        claims = {
            "iss": self.url, "aud": self.client_id, "sub": f"user-{user}", "iat": t, "exp": t + 300, "nonce": nonce,
            "name": f"Learner {user}",
            LTI + "version": "1.3.0", LTI + "deployment_id": self.deployment_id,
            LTI + "roles": ["http://purl.imsglobal.org/vocab/lis/v2/membership#Learner"],
        }
        if message_hint == "deep_link":
            claims.update({
                LTI + "message_type": "LtiDeepLinkingRequest",
                LTI + "roles": ["http://purl.imsglobal.org/vocab/lis/v2/membership#Instructor"],
                DL: {"deep_link_return_url": f"{self.url}/deep-link-return", "accept_types": ["ltiResourceLink"],
                     "accept_presentation_document_targets": ["iframe", "window"], "data": "opaque-123"},
            })
        else:
            exercise = message_hint or "drive-a-square"
            claims.update({
                LTI + "message_type": "LtiResourceLinkRequest",
                LTI + "resource_link": {"id": f"unit-{exercise}"},
                LTI + "target_link_uri": self.tool_launch_url.replace("/lti/launch", f"/lti/exercise/{exercise}"),
                AGS: {"scope": [SCORE_SCOPE], "lineitem": f"{self.url}/lineitems/{exercise}?course=c1"},
            })
        claims.update(self.overrides)
        return claims

    def sign(self, claims: dict) -> str:
        return jwt.encode(claims, self.sign_key or self.key, algorithm="RS256", headers={"kid": self.kid})

    def jwks(self) -> dict:
        import json

        jwk = json.loads(jwt.algorithms.RSAAlgorithm.to_jwk(self.key.public_key()))
        return {"keys": [{**jwk, "kid": self.kid, "alg": "RS256", "use": "sig"}]}

    def login_start_url(self, user: str = "alice", exercise: str = "drive-a-square",
                        message_hint: str | None = None, target: str | None = None,
                        storage_target: str | None = None) -> str:
        """What a course page links to: the tool's OIDC login initiation (with the name of its
        client-side storage frame when the page has one)."""
        target = target or self.tool_launch_url.replace("/lti/launch", f"/lti/exercise/{exercise}")
        query = {"iss": self.url, "login_hint": user, "target_link_uri": target, "client_id": self.client_id,
                 "lti_message_hint": message_hint or exercise, "lti_deployment_id": self.deployment_id}
        if storage_target:
            query["lti_storage_target"] = storage_target
        return self.tool_login_url + "?" + urllib.parse.urlencode(query)

    # -- the web side -------------------------------------------------------------------------
    def _tool_key(self, token: str):
        return jwt.PyJWKClient(self.tool_jwks_url).get_signing_key_from_jwt(token).key

    def _make_app(self) -> Flask:
        app = Flask("test-lti-platform")

        @app.get("/jwks.json")
        def jwks():
            return jsonify(self.jwks())

        @app.route("/auth", methods=["GET", "POST"])
        def auth():
            p = request.values
            if (p.get("client_id") != self.client_id or p.get("redirect_uri") != self.tool_launch_url
                    or p.get("response_type") != "id_token" or p.get("scope") != "openid"
                    or p.get("response_mode") != "form_post" or not p.get("nonce") or not p.get("state")):
                abort(400, "bad authentication request")
            claims = self.claims_for(p["login_hint"], p["nonce"], p.get("lti_message_hint", ""))
            self.issued.append(claims)
            token = self.sign(claims)
            return (f'<!doctype html><title>to the tool</title><form id="f" method="post" '
                    f'action="{html.escape(p["redirect_uri"])}"><input type="hidden" name="id_token" value="{token}">'
                    f'<input type="hidden" name="state" value="{html.escape(p["state"])}"></form>'
                    '<script>document.getElementById("f").submit()</script>')

        @app.post("/token")
        def token():
            f = request.form
            if (f.get("grant_type") != "client_credentials"
                    or f.get("client_assertion_type") != "urn:ietf:params:oauth:client-assertion-type:jwt-bearer"):
                return jsonify(error="unsupported_grant_type"), 400
            assertion = f.get("client_assertion", "")
            try:
                claims = jwt.decode(assertion, self._tool_key(assertion), algorithms=["RS256"],
                                    audience=f"{self.url}/token", issuer=self.client_id,
                                    options={"require": ["exp", "iat", "jti", "sub"]})
            except jwt.PyJWTError as exc:
                return jsonify(error="invalid_client", error_description=str(exc)), 401
            if claims["sub"] != self.client_id or SCORE_SCOPE not in f.get("scope", "").split():
                return jsonify(error="invalid_scope"), 400
            issued = secrets.token_urlsafe(16)
            self.access_tokens.add(issued)
            return jsonify(access_token=issued, token_type="Bearer", expires_in=3600, scope=SCORE_SCOPE)

        @app.post("/lineitems/<item>/scores")
        def scores(item):
            auth = request.headers.get("Authorization", "")
            if not auth.startswith("Bearer ") or auth[7:] not in self.access_tokens:
                return jsonify(error="unauthorized"), 401
            if request.mimetype != "application/vnd.ims.lis.v1.score+json" or request.args.get("course") != "c1":
                return jsonify(error="bad request"), 400
            self.scores.append({"lineitem": item, **request.get_json(force=True)})
            return "", 204

        @app.post("/deep-link-return")
        def deep_link_return():
            token = request.form.get("JWT", "")
            claims = jwt.decode(token, self._tool_key(token), algorithms=["RS256"], audience=self.url,
                                issuer=self.client_id)
            self.deep_link_responses.append(claims)
            return "<!doctype html><title>course</title><p id='picked'>Exercise added to the course.</p>"

        @app.get("/course/<exercise>")
        def course(exercise):
            """A course unit framing the tool; ``?storage=0``: a platform without client-side storage."""
            storage = request.args.get("storage", "1") == "1"
            src = html.escape(self.login_start_url(request.args.get("user", "alice"), exercise,
                                                   storage_target=STORAGE_FRAME if storage else None))
            return (f"<!doctype html><title>Course unit</title><h1>Course unit: {html.escape(exercise)}</h1>"
                    + (STORAGE_IFRAME if storage else "")
                    + f'<iframe id="tool" src="{src}" width="1000" height="700" allow="fullscreen"></iframe>')

        @app.get("/storage")
        def storage():
            """LTI client-side postMessage storage: the platform's first-party frame keeps the
            tool's values (per browser), answering only the tool's origin."""
            tool_origin = "/".join(self.tool_launch_url.split("/")[:3])
            return STORAGE_PAGE.replace("TOOL_ORIGIN", tool_origin)

        @app.get("/forged")
        def forged():
            """A course page on which someone else's launch form is posted into the frame (login CSRF)."""
            return ("<!doctype html><title>Forged</title><h1>Forged launch</h1>" + STORAGE_IFRAME
                    + '<iframe id="tool" name="tool" src="/forged-form" width="1000" height="700"></iframe>')

        @app.get("/forged-form")
        def forged_form():
            fields = "".join(f'<input type="hidden" name="{k}" value="{html.escape(v)}">'
                             for k, v in self.forged_fields.items())
            return (f'<!doctype html><form id="f" method="post" action="{html.escape(self.tool_launch_url)}">'
                    f'{fields}</form><script>document.getElementById("f").submit()</script>')

        return app
