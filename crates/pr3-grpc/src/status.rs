//! gRPC statuses with `google.rpc` error details, so that a client (or grpcurl's
//! `-v`) learns which field was wrong, which resource is missing or which condition
//! failed, not only a sentence. Each service maps its typed errors to these in one
//! `From<Error> for Status`; handlers never build a `Status` by hand.

use tonic::{Code, Status};
use tonic_types::{ErrorDetails, StatusExt};

/// INVALID_ARGUMENT with a BadRequest field violation: `field` is the request
/// field's path as the proto names it (`image.data`, `window.max_offset_px`).
pub fn invalid_argument(field: &str, description: impl Into<String>) -> Status {
    let description = description.into();
    let message = format!("{field}: {description}");
    Status::with_error_details(
        Code::InvalidArgument,
        message,
        ErrorDetails::with_bad_request_violation(field, description),
    )
}

/// NOT_FOUND with ResourceInfo: `resource_type` (`model`, `recipe`, `job`) and the
/// name the caller asked for.
pub fn not_found(resource_type: &str, name: &str, description: impl Into<String>) -> Status {
    let description = description.into();
    Status::with_error_details(
        Code::NotFound,
        format!("{resource_type} {name:?} not found: {description}"),
        ErrorDetails::with_resource_info(resource_type, name, "", description),
    )
}

/// FAILED_PRECONDITION with a PreconditionFailure: the system is not in the state
/// the call needs (`violation_type` such as `MODEL_NOT_READY`, about `subject`).
pub fn failed_precondition(violation_type: &str, subject: &str, description: impl Into<String>) -> Status {
    let description = description.into();
    Status::with_error_details(
        Code::FailedPrecondition,
        description.clone(),
        ErrorDetails::with_precondition_failure_violation(violation_type, subject, description),
    )
}

/// RESOURCE_EXHAUSTED: a full queue or limit; the caller may retry later.
pub fn resource_exhausted(description: impl Into<String>) -> Status {
    Status::resource_exhausted(description)
}

/// DEADLINE_EXCEEDED: the caller's deadline passed before the answer was ready.
pub fn deadline_exceeded(description: impl Into<String>) -> Status {
    Status::deadline_exceeded(description)
}

/// UNAVAILABLE: a dependency (database, robot link) is down; retryable.
pub fn unavailable(description: impl Into<String>) -> Status {
    Status::unavailable(description)
}

/// INTERNAL for a fault the caller cannot act on: the whole chain goes to the log
/// with `context`, the caller gets an opaque message that points at it.
pub fn internal(context: &str, error: &(dyn std::error::Error + 'static)) -> Status {
    let mut chain = error.to_string();
    let mut source = error.source();
    while let Some(cause) = source {
        chain.push_str(": ");
        chain.push_str(&cause.to_string());
        source = cause.source();
    }
    tracing::error!(context, error = %chain, "internal error");
    Status::internal(format!("internal error while {context}; the server's log has the details"))
}

/// ABORTED: a concurrent change got in first; read again and retry.
pub fn aborted(description: impl Into<String>) -> Status {
    Status::aborted(description)
}

/// The status a store's error means: `context` says what the service was doing,
/// for the log of an INTERNAL one.
#[cfg(feature = "store")]
pub fn store(error: &pr3_store::StoreError, context: &str) -> Status {
    use pr3_store::StoreError;
    match error {
        StoreError::NotFound { kind, name } => not_found(kind, name, "not in the store"),
        StoreError::AlreadyExists { .. } => Status::already_exists(error.to_string()),
        StoreError::FailedPrecondition(message) => failed_precondition("STATE", "", message.clone()),
        StoreError::Conflict(message) => aborted(message.clone()),
        StoreError::Invalid { field, reason } => invalid_argument(field, reason.clone()),
        StoreError::InvalidPath { path, reason } => invalid_argument(path, reason.clone()),
        StoreError::Unavailable(message) => unavailable(message.clone()),
        StoreError::Internal { .. } => internal(context, error),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_invalid_argument_names_its_field_in_the_details() {
        let status = invalid_argument("image.data", "not a PNG or JPEG image");
        assert_eq!(status.code(), Code::InvalidArgument);
        assert_eq!(status.message(), "image.data: not a PNG or JPEG image");
        let details = status.get_error_details();
        let violations = &details.bad_request().expect("a BadRequest detail").field_violations;
        assert_eq!(violations.len(), 1);
        assert_eq!(violations[0].field, "image.data");
    }

    #[test]
    fn not_found_carries_the_resource_asked_for() {
        let status = not_found("model", "duck@7", "served versions: 1, 2");
        assert_eq!(status.code(), Code::NotFound);
        let info = status.get_error_details().resource_info().cloned().expect("a ResourceInfo detail");
        assert_eq!((info.resource_type.as_str(), info.resource_name.as_str()), ("model", "duck@7"));
    }

    #[test]
    fn internal_hides_the_cause_from_the_caller() {
        let cause = std::io::Error::other("disk /var/secret full");
        let status = internal("writing the model", &cause);
        assert_eq!(status.code(), Code::Internal);
        assert!(!status.message().contains("secret"), "{}", status.message());
    }
}
