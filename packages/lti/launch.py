"""Validating an LTI 1.3 launch: the id_token a platform posts after the OIDC login, checked
against that platform's JWKS (signature, issuer, audience, expiry, nonce, deployment, message
type, version). Every refusal is a ``LaunchRefused`` with a reason a person can read."""

from __future__ import annotations

import secrets
import threading
import time
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # imported where used: PyJWT loads cryptography (~8 MiB) only when a course uses the tool
    import jwt

CLAIM = "https://purl.imsglobal.org/spec/lti/claim/"
AGS_CLAIM = "https://purl.imsglobal.org/spec/lti-ags/claim/endpoint"
DL_CLAIM = "https://purl.imsglobal.org/spec/lti-dl/claim/deep_linking_settings"
RESOURCE_LINK, DEEP_LINKING = "LtiResourceLinkRequest", "LtiDeepLinkingRequest"
MESSAGE_TYPES = {RESOURCE_LINK, DEEP_LINKING}
LEEWAY_S = 30  # clock skew between the platform and us


class LaunchRefused(Exception):
    pass


class JwksCache:
    """One PyJWKClient per platform JWKS URL (keys are cached; an unknown kid refetches)."""

    def __init__(self):
        self._clients: dict[str, jwt.PyJWKClient] = {}
        self._lock = threading.Lock()

    def signing_key(self, jwks_url: str, token: str):
        import jwt

        with self._lock:
            client = self._clients.setdefault(jwks_url, jwt.PyJWKClient(jwks_url, cache_keys=True, lifespan=300,
                                                                        timeout=10))
        try:
            return client.get_signing_key_from_jwt(token).key
        except jwt.PyJWKClientConnectionError as exc:
            raise LaunchRefused(f"the platform's keys ({jwks_url}) could not be fetched: {exc}") from exc
        except (jwt.PyJWKClientError, jwt.DecodeError) as exc:
            raise LaunchRefused(f"the launch is not signed by a key of the platform: {exc}") from exc


def validate(id_token: str, platform: dict, nonce: str, jwks: JwksCache) -> dict:
    """The launch's claims, or ``LaunchRefused``."""
    import jwt

    key = jwks.signing_key(platform["jwks_url"], id_token)
    try:
        claims = jwt.decode(
            id_token, key, algorithms=["RS256"], audience=platform["client_id"], issuer=platform["issuer"],
            leeway=LEEWAY_S, options={"require": ["exp", "iat", "iss", "aud", "sub", "nonce"]},
        )
    except jwt.ExpiredSignatureError as exc:
        raise LaunchRefused("the launch has expired; open the exercise from the course again") from exc
    except jwt.InvalidAudienceError as exc:
        raise LaunchRefused("the launch is meant for another tool (wrong audience)") from exc
    except jwt.InvalidIssuerError as exc:
        raise LaunchRefused("the launch comes from another platform than the one that started it") from exc
    except jwt.InvalidSignatureError as exc:
        raise LaunchRefused("the launch's signature is not valid") from exc
    except jwt.InvalidTokenError as exc:
        raise LaunchRefused(f"the launch is not valid: {exc}") from exc
    aud = claims["aud"]
    if isinstance(aud, list) and len(aud) > 1 and claims.get("azp") != platform["client_id"]:
        raise LaunchRefused("the launch names several audiences and not us as the authorized party")
    if claims["nonce"] != nonce:
        raise LaunchRefused("the launch's nonce does not belong to this login (a replayed or reused launch)")
    if claims.get(CLAIM + "version") != "1.3.0":
        raise LaunchRefused(f"LTI version {claims.get(CLAIM + 'version')!r} is not supported (1.3.0 is)")
    message_type = claims.get(CLAIM + "message_type")
    if message_type not in MESSAGE_TYPES:
        raise LaunchRefused(f"message type {message_type!r} is not supported")
    deployment = claims.get(CLAIM + "deployment_id")
    if deployment not in platform["deployment_ids"]:
        raise LaunchRefused(f"deployment {deployment!r} is not registered for this platform")
    if not str(claims["sub"]).strip():
        raise LaunchRefused("the launch names no user (anonymous launches are not supported)")
    if message_type == RESOURCE_LINK and not (claims.get(CLAIM + "resource_link") or {}).get("id"):
        raise LaunchRefused("the launch names no resource link")
    if message_type == DEEP_LINKING and not (claims.get(DL_CLAIM) or {}).get("deep_link_return_url"):
        raise LaunchRefused("the deep-linking request names no return URL")
    return claims


def deep_linking_response(claims: dict, platform: dict, items: list[dict], sign, now: float | None = None) -> str:
    """The signed LtiDeepLinkingResponse returning ``items`` (content items) to the platform."""
    t = int(now if now is not None else time.time())
    settings = claims[DL_CLAIM]
    response = {
        "iss": platform["client_id"], "aud": platform["issuer"], "iat": t, "exp": t + 300,
        "nonce": secrets.token_urlsafe(16),
        CLAIM + "message_type": "LtiDeepLinkingResponse", CLAIM + "version": "1.3.0",
        CLAIM + "deployment_id": claims[CLAIM + "deployment_id"],
        "https://purl.imsglobal.org/spec/lti-dl/claim/content_items": items,
    }
    if settings.get("data") is not None:
        response["https://purl.imsglobal.org/spec/lti-dl/claim/data"] = settings["data"]
    return sign(response)
