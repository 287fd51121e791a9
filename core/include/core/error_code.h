// ErrorCode: every machine-readable error code of servodrift, one
// enumeration. The wire string of a code (ErrorCodeName) is what clients see
// in `{"error": {"code": ...}}` bodies (server/ARCHITECTURE.md, "Errors"),
// the CLI's error object and the stored fit results; it never changes once
// shipped. The HTTP status of each code is given by one exhaustive switch in
// the HTTP room (net/router.h HttpStatusForError), the JSON body by one
// builder (wire/error_json.h).
//
// A new code: one line in SERVODRIFT_ERROR_CODES (grouped by the room that
// emits it; every code is emitted somewhere) and its status in
// HttpStatusForError.
#pragma once

#include <cstddef>
#include <cstdint>
#include <optional>
#include <string_view>

namespace servodrift::core {

// X(enumerator, wire string), grouped by the room that emits the code.
#define SERVODRIFT_ERROR_CODES(X)                                             \
  /* core: records, windows and fits */                                       \
  X(kEmptyInput, "empty_input")                                               \
  X(kEmptyWindow, "empty_window")                                             \
  X(kWindowTooShort, "window_too_short")                                      \
  X(kWindowTooSparse, "window_too_sparse")                                    \
  X(kNoConvergence, "no_convergence")                                         \
  X(kNonFinite, "non_finite")                                                 \
  X(kUnsorted, "unsorted")                                                    \
  X(kLengthMismatch, "length_mismatch")                                       \
  X(kBadPlan, "bad_plan")                                                     \
  X(kBadMethod, "bad_method")                                                 \
  X(kBadOption, "bad_option")                                                 \
  X(kDegenerate, "degenerate")                                                \
  X(kBadInterval, "bad_interval")                                             \
  X(kTooShort, "too_short")                                                   \
  X(kTooFewCampaigns, "too_few_campaigns")                                    \
  /* wire: CSV, NDJSON and the TCP line protocol */                           \
  X(kBadHeader, "bad_header")                                                 \
  X(kBadRow, "bad_row")                                                       \
  X(kConflictingDuplicate, "conflicting_duplicate")                           \
  X(kTimestampUnit, "timestamp_unit")                                         \
  X(kBadHello, "bad_hello")                                                   \
  X(kBadMessage, "bad_message")                                               \
  X(kUsage, "usage")                                                          \
  X(kIo, "io")                                                                \
  /* storage */                                                               \
  X(kNotFound, "not_found")                                                   \
  X(kAlreadyExists, "already_exists")                                         \
  X(kRunNotActive, "run_not_active")                                          \
  X(kRunActive, "run_active")                                                 \
  X(kRunDeleted, "run_deleted")                                               \
  X(kRunSignedOff, "run_signed_off")                                          \
  X(kInvalidArgument, "invalid_argument")                                     \
  X(kCorruptBlock, "corrupt_block")                                           \
  X(kRandomFailed, "random_failed")                                           \
  X(kSchemaTooOld, "schema_too_old")                                          \
  X(kSchemaTooNew, "schema_too_new")                                          \
  X(kMigrationFailed, "migration_failed")                                     \
  X(kDatabaseInUse, "database_in_use")                                        \
  X(kBackupCheckFailed, "backup_check_failed")                                \
  /* storage: SQLite's primary result codes (storage/sqlite.h SqliteError) */ \
  X(kSqliteOk, "sqlite_ok")                                                   \
  X(kSqliteError, "sqlite_error")                                             \
  X(kSqliteInternal, "sqlite_internal")                                       \
  X(kSqlitePerm, "sqlite_perm")                                               \
  X(kSqliteAbort, "sqlite_abort")                                             \
  X(kSqliteBusy, "sqlite_busy")                                               \
  X(kSqliteLocked, "sqlite_locked")                                           \
  X(kSqliteNomem, "sqlite_nomem")                                             \
  X(kSqliteReadonly, "sqlite_readonly")                                       \
  X(kSqliteInterrupt, "sqlite_interrupt")                                     \
  X(kSqliteIoerr, "sqlite_ioerr")                                             \
  X(kSqliteCorrupt, "sqlite_corrupt")                                         \
  X(kSqliteNotfound, "sqlite_notfound")                                       \
  X(kSqliteFull, "sqlite_full")                                               \
  X(kSqliteCantopen, "sqlite_cantopen")                                       \
  X(kSqliteProtocol, "sqlite_protocol")                                       \
  X(kSqliteEmpty, "sqlite_empty")                                             \
  X(kSqliteSchema, "sqlite_schema")                                           \
  X(kSqliteToobig, "sqlite_toobig")                                           \
  X(kSqliteConstraint, "sqlite_constraint")                                   \
  X(kSqliteMismatch, "sqlite_mismatch")                                       \
  X(kSqliteMisuse, "sqlite_misuse")                                           \
  X(kSqliteNolfs, "sqlite_nolfs")                                             \
  X(kSqliteAuth, "sqlite_auth")                                               \
  X(kSqliteFormat, "sqlite_format")                                           \
  X(kSqliteRange, "sqlite_range")                                             \
  X(kSqliteNotadb, "sqlite_notadb")                                           \
  X(kSqliteNotice, "sqlite_notice")                                           \
  X(kSqliteWarning, "sqlite_warning")                                         \
  X(kSqliteRow, "sqlite_row")                                                 \
  X(kSqliteDone, "sqlite_done")                                               \
  X(kSqliteUnknown, "sqlite_unknown")                                         \
  /* reports */                                                               \
  X(kCryptoFailed, "crypto_failed")                                           \
  X(kIoError, "io_error")                                                     \
  X(kQueueFull, "queue_full")                                                 \
  X(kStopped, "stopped")                                                      \
  X(kBadStoredFit, "bad_stored_fit")                                          \
  /* campaigns */                                                             \
  X(kBadWindow, "bad_window")                                                 \
  X(kCorruptLimits, "corrupt_limits")                                         \
  X(kAlreadyStarted, "already_started")                                       \
  X(kAttemptsExhausted, "attempts_exhausted")                                 \
  X(kBadJob, "bad_job")                                                       \
  X(kWriterUnavailable, "writer_unavailable")                                 \
  /* net: HTTP server, router, listeners, static files; tls */                \
  X(kBadRequest, "bad_request")                                               \
  X(kPayloadTooLarge, "payload_too_large")                                    \
  X(kHeaderTooLarge, "header_too_large")                                      \
  X(kNotImplemented, "not_implemented")                                       \
  X(kTooManyConnections, "too_many_connections")                              \
  X(kTooManyStreams, "too_many_streams")                                      \
  X(kUnauthorized, "unauthorized")                                            \
  X(kForbidden, "forbidden")                                                  \
  X(kTooManyRequests, "too_many_requests")                                    \
  X(kMethodNotAllowed, "method_not_allowed")                                  \
  X(kStorageUnavailable, "storage_unavailable")                               \
  X(kListenFailed, "listen_failed")                                           \
  X(kBadListen, "bad_listen")                                                 \
  X(kWebRoot, "web_root")                                                     \
  X(kTlsConfig, "tls_config")                                                 \
  X(kInternal, "internal")                                                    \
  /* api */                                                                   \
  X(kBadJson, "bad_json")                                                     \
  X(kBadParam, "bad_param")                                                   \
  X(kUnsupportedMediaType, "unsupported_media_type")                          \
  X(kNotReady, "not_ready")                                                   \
  X(kBusy, "busy")                                                            \
  X(kEmptyPeriod, "empty_period")                                             \
  X(kIdempotencyConflict, "idempotency_conflict")                             \
  /* client (feed) */                                                         \
  X(kBadServer, "bad_server")                                                 \
  X(kUnreachable, "unreachable")                                              \
  X(kHelloRefused, "hello_refused")                                           \
  X(kTls, "tls")                                                              \
  /* app: settings */                                                         \
  X(kConfigIo, "config_io")                                                   \
  X(kConfigParse, "config_parse")                                             \
  X(kConfigValue, "config_value")

enum class ErrorCode : std::uint8_t {
#define SERVODRIFT_ERROR_CODE_ENUMERATOR(name, wire) name,
  SERVODRIFT_ERROR_CODES(SERVODRIFT_ERROR_CODE_ENUMERATOR)
#undef SERVODRIFT_ERROR_CODE_ENUMERATOR
};

// Every code, in declaration order (for tests and tables).
inline constexpr ErrorCode kAllErrorCodes[] = {
#define SERVODRIFT_ERROR_CODE_VALUE(name, wire) ErrorCode::name,
    SERVODRIFT_ERROR_CODES(SERVODRIFT_ERROR_CODE_VALUE)
#undef SERVODRIFT_ERROR_CODE_VALUE
};

namespace detail {
inline constexpr std::string_view kErrorCodeNames[] = {
#define SERVODRIFT_ERROR_CODE_NAME(name, wire) wire,
    SERVODRIFT_ERROR_CODES(SERVODRIFT_ERROR_CODE_NAME)
#undef SERVODRIFT_ERROR_CODE_NAME
};
}  // namespace detail

// The wire string of `code` ("window_too_short"). Points into a string
// literal: NUL-terminated and valid for the program's lifetime.
constexpr std::string_view ErrorCodeName(ErrorCode code) {
  return detail::kErrorCodeNames[static_cast<std::size_t>(code)];
}

// The code whose wire string is `name`, or nullopt for a string that is not
// one (e.g. a code read back from a stored result written by another
// version).
constexpr std::optional<ErrorCode> ParseErrorCode(std::string_view name) {
  for (ErrorCode c : kAllErrorCodes) {
    if (ErrorCodeName(c) == name) return c;
  }
  return std::nullopt;
}

}  // namespace servodrift::core
