// The hash-chained audit trail (storage/audit_log.h).
#include "storage/audit_log.h"

#include <openssl/evp.h>

#include <algorithm>
#include <charconv>
#include <nlohmann/json.hpp>
#include <utility>

namespace servodrift::server {

namespace {

#define SD_AUDIT_STMT(var, db, sql)          \
  auto var##_r = (db).Cached(sql);           \
  if (!var##_r.ok()) return var##_r.error(); \
  CachedStatement var = std::move(var##_r).value()

void Field(std::string& out, std::string_view v) {
  out += std::to_string(v.size());
  out += ':';
  out += v;
}

std::string Shortest(double v) {
  char buf[64];
  const auto [p, ec] = std::to_chars(buf, buf + sizeof buf, v);
  return ec == std::errc() ? std::string(buf, p) : std::string("nan");
}

std::string Sha256Hex(std::string_view data) {
  unsigned char md[EVP_MAX_MD_SIZE];
  unsigned int len = 0;
  EVP_Digest(data.data(), data.size(), md, &len, EVP_sha256(), nullptr);
  static constexpr char kHex[] = "0123456789abcdef";
  std::string out;
  out.reserve(2 * len);
  for (unsigned int i = 0; i < len; ++i) {
    out += kHex[md[i] >> 4];
    out += kHex[md[i] & 15];
  }
  return out;
}

bool IsJson(std::string_view text) {
  return !nlohmann::json::parse(text, nullptr, /*allow_exceptions=*/false).is_discarded();
}

// Columns: seq, at, actor, role, action, target, before_json, after_json,
// prev_hash, hash.
AuditEntry ReadRow(const Statement& st) {
  AuditEntry a;
  a.seq = st.ColumnInt64(0);
  a.entry.at = st.ColumnDouble(1);
  a.entry.actor = std::string(st.ColumnText(2));
  a.entry.role = std::string(st.ColumnText(3));
  a.entry.action = std::string(st.ColumnText(4));
  a.entry.target = std::string(st.ColumnText(5));
  a.entry.before_json = std::string(st.ColumnText(6));
  a.entry.after_json = std::string(st.ColumnText(7));
  a.prev_hash = std::string(st.ColumnText(8));
  a.hash = std::string(st.ColumnText(9));
  return a;
}

}  // namespace

std::string AuditRowHash(std::string_view prev_hash, std::int64_t seq, const AuditEntrySpec& e) {
  std::string text;
  text.reserve(prev_hash.size() + e.before_json.size() + e.after_json.size() + 128);
  Field(text, prev_hash);
  Field(text, std::to_string(seq));
  Field(text, Shortest(e.at));
  Field(text, e.actor);
  Field(text, e.role);
  Field(text, e.action);
  Field(text, e.target);
  Field(text, e.before_json);
  Field(text, e.after_json);
  return Sha256Hex(text);
}

core::Result<AuditEntry> AppendAudit(Store& s, const AuditEntrySpec& e) {
  if (e.actor.empty() || e.action.empty() || e.target.empty()) {
    return core::Error{core::ErrorCode::kInvalidArgument,
                       "an audit entry needs an actor, an action and a target"};
  }
  if (!IsJson(e.before_json) || !IsJson(e.after_json)) {
    return core::Error{core::ErrorCode::kInvalidArgument,
                       "an audit entry's before and after must be JSON"};
  }
  AuditEntry out;
  out.entry = e;
  out.prev_hash = std::string(kAuditGenesisHash);
  out.seq = 1;
  {
    SD_AUDIT_STMT(last, s.db(), "SELECT seq, hash FROM audit_log ORDER BY seq DESC LIMIT 1");
    auto row = last->Step();
    if (!row) return row.error();
    if (*row) {
      out.seq = last->ColumnInt64(0) + 1;
      out.prev_hash = std::string(last->ColumnText(1));
    }
  }
  out.hash = AuditRowHash(out.prev_hash, out.seq, e);
  SD_AUDIT_STMT(st, s.db(),
                "INSERT INTO audit_log(seq, at, actor, role, action, target, before_json, "
                "after_json, prev_hash, hash) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10)");
  st->Bind(1, out.seq)
      .Bind(2, e.at)
      .Bind(3, e.actor)
      .Bind(4, e.role)
      .Bind(5, e.action)
      .Bind(6, e.target)
      .Bind(7, e.before_json)
      .Bind(8, e.after_json)
      .Bind(9, out.prev_hash)
      .Bind(10, out.hash);
  if (auto r = st->Run(); !r) return r.error();
  return out;
}

core::Result<std::vector<AuditEntry>> ListAudit(StoreReader& r, const AuditFilter& f) {
  SD_AUDIT_STMT(st, r.db(),
                "SELECT seq, at, actor, role, action, target, before_json, after_json, "
                "prev_hash, hash FROM audit_log WHERE seq > ?1 "
                "AND (?2 IS NULL OR target = ?2) AND (?3 IS NULL OR actor = ?3) "
                "ORDER BY seq LIMIT ?4");
  st->Bind(1, f.after_seq).Bind(2, f.target).Bind(3, f.actor).Bind(4, std::clamp(f.limit, 1, 1000));
  std::vector<AuditEntry> out;
  while (true) {
    auto row = st->Step();
    if (!row) return row.error();
    if (!*row) break;
    out.push_back(ReadRow(*st));
  }
  return out;
}

core::Result<AuditChainCheck> VerifyAuditChain(StoreReader& r) {
  SD_AUDIT_STMT(st, r.db(),
                "SELECT seq, at, actor, role, action, target, before_json, after_json, "
                "prev_hash, hash FROM audit_log ORDER BY seq");
  AuditChainCheck out;
  std::string prev(kAuditGenesisHash);
  std::int64_t prev_seq = 0;
  while (true) {
    auto row = st->Step();
    if (!row) return row.error();
    if (!*row) break;
    const AuditEntry a = ReadRow(*st);
    ++out.entries;
    if (out.first_broken_seq) continue;  // count the rest
    const auto broken = [&](std::string why) {
      out.first_broken_seq = a.seq;
      out.reason = std::move(why);
    };
    if (a.seq != prev_seq + 1) {
      broken(std::string("seq ") + std::to_string(a.seq) + " follows " + std::to_string(prev_seq) +
             ": an entry is missing");
    } else if (a.prev_hash != prev) {
      broken("its prev_hash is not the hash of the entry before it");
    } else if (AuditRowHash(a.prev_hash, a.seq, a.entry) != a.hash) {
      broken("its hash does not match its content: the entry was changed");
    }
    prev = a.hash;
    prev_seq = a.seq;
  }
  return out;
}

}  // namespace servodrift::server
