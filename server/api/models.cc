// HTTP API, gyro models: the list of models and a model's fleet control
// charts (reports/model_spc.h; the statistics in core/spc.h, METHOD.md §9).
#include "api_impl.h"
#include "reports/model_spc.h"

namespace servodrift::server {

void Api::Impl::ListModels(Request&, const PathParams&, Reply reply) {
  auto out = readers.With([&](StoreReader& r) { return ModelsJson(r); });
  if (!out) return reply(Response::FromError(out.error()));
  reply(Response::Json(200, *out));
}

void Api::Impl::GetModelSpc(Request& req, const PathParams& p, Reply reply) {
  auto spc = ParseModelSpcQuery(req.query);
  if (!spc) return reply(Response::FromError(spc.error()));
  auto out =
      readers.With([&](StoreReader& r) { return ModelSpcJson(r, p.at("model"), spc.value()); });
  if (!out) return reply(Response::FromError(out.error()));
  reply(Response::Json(200, *out));
}

}  // namespace servodrift::server
