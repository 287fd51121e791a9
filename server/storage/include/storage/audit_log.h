// The audit trail (schema/0006_users_audit.sql, audit_log): one row per write
// of the API — who (actor, role), when (at), what (action, target) and the
// state before and after as JSON — in a hash chain: each row's hash is
// SHA-256 over the previous row's hash and the row's canonical text
// (AuditRowHash), so changing, removing or reordering a row breaks every
// hash after it. The migration's triggers refuse UPDATE and DELETE.
//
// AppendAudit joins the caller's transaction: called inside the writer job
// that makes the change (api/: Api::Impl::SubmitAudited), the entry commits
// or rolls back with it.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/result.h"
#include "storage/store.h"

namespace servodrift::server {

struct AuditEntrySpec {
  double at = 0;  // Unix seconds
  std::string actor, role, action, target;
  std::string before_json = "null", after_json = "null";  // JSON texts
};

struct AuditEntry {
  std::int64_t seq = 0;
  AuditEntrySpec entry;
  std::string prev_hash, hash;  // 64 lower-case hex digits
};

// prev_hash of the first row: 64 zeros.
inline constexpr std::string_view kAuditGenesisHash =
    "0000000000000000000000000000000000000000000000000000000000000000";

// SHA-256 (hex) of prev_hash followed by the canonical row: the fields seq,
// at (shortest round-trip decimal, std::to_chars), actor, role, action,
// target, before_json, after_json, each written as <byte length>:<bytes>;
// so no field can bleed into the next.
std::string AuditRowHash(std::string_view prev_hash, std::int64_t seq, const AuditEntrySpec& e);

// Appends an entry after the newest one (seq = last + 1, prev_hash = its
// hash) and returns it. "invalid_argument" for an empty actor, action or
// target or a before/after that is not JSON; sqlite_*.
core::Result<AuditEntry> AppendAudit(Store& s, const AuditEntrySpec& e);

struct AuditFilter {
  std::int64_t after_seq = 0;  // entries with seq > after_seq
  int limit = 100;             // clamped to [1, 1000]
  std::optional<std::string> target, actor;
};

// Entries in seq order.
core::Result<std::vector<AuditEntry>> ListAudit(StoreReader& r, const AuditFilter& f);

struct AuditChainCheck {
  std::int64_t entries = 0;
  // The first seq whose prev_hash is not the previous row's hash, whose hash
  // is not AuditRowHash of its row, or which does not follow the previous
  // seq by one; nullopt when the chain is intact.
  std::optional<std::int64_t> first_broken_seq;
  std::string reason;  // why it is broken ("" when intact)
};

// Walks the whole chain in seq order in one read snapshot.
core::Result<AuditChainCheck> VerifyAuditChain(StoreReader& r);

}  // namespace servodrift::server
