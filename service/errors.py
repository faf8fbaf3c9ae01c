"""The exception classes of :mod:`service`: each knows its HTTP status and error code."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "AuthenticationError",
    "ConflictError",
    "FieldProblem",
    "InvalidInputError",
    "MergePendingError",
    "NotFoundError",
    "PayloadTooLargeError",
    "PermissionDeniedError",
    "ServiceError",
    "StorageBusyError",
    "StorageUnavailableError",
    "TooManyStreamsError",
    "UnsupportedMediaTypeError",
]


@dataclass(frozen=True)
class FieldProblem:
    """One field of a request and what is wrong with it."""

    field: str
    message: str
    type: str


class ServiceError(Exception):
    """Base class of the service's errors; the message is safe to show to a client."""

    status_code: int = 500
    code: str = "internal_error"
    retry_after: int | None = None
    """Seconds for a ``Retry-After`` header, when the client should simply try again."""

    def __init__(self, message: str, *, fields: tuple[FieldProblem, ...] = ()) -> None:
        super().__init__(message)
        self.message = message
        self.fields = fields


class NotFoundError(ServiceError):
    """An unknown space, robot, or an absent representation (e.g. no grid)."""

    status_code = 404
    code = "not_found"


class MergePendingError(NotFoundError):
    """The space exists but its first merge has not completed yet."""

    code = "merge_pending"


class ConflictError(ServiceError):
    """The request contradicts what is stored (an older seq, a changed body, a full space)."""

    status_code = 409
    code = "conflict"


class InvalidInputError(ServiceError):
    """The request is malformed; ``fields`` names each field and its problem."""

    status_code = 422
    code = "validation_error"


class PayloadTooLargeError(ServiceError):
    """The request body is larger than the configured limit."""

    status_code = 413
    code = "payload_too_large"


class UnsupportedMediaTypeError(ServiceError):
    """The request body is not JSON."""

    status_code = 415
    code = "unsupported_media_type"


class AuthenticationError(ServiceError):
    """No bearer token, or one the service does not know."""

    status_code = 401
    code = "unauthorized"


class PermissionDeniedError(ServiceError):
    """A known token that may not do this (e.g. a robot writing another robot's map)."""

    status_code = 403
    code = "forbidden"


class StorageUnavailableError(ServiceError):
    """The database cannot be reached."""

    status_code = 503
    code = "unavailable"


class StorageBusyError(StorageUnavailableError):
    """The database's writer lock was not free within the lock timeout; retry shortly."""

    code = "busy"
    retry_after = 1


class TooManyStreamsError(ServiceError):
    """The client holds as many event streams as it may."""

    status_code = 429
    code = "too_many_requests"
    retry_after = 5
