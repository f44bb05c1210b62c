// The operators being served (operator_registry.hpp).
#include "operator_registry.hpp"

#include <spdlog/spdlog.h>

namespace fovea::server::net {

void Operator::sample_streams(std::int64_t now_ns) {
  std::lock_guard lk(rate_mutex);
  if (!rate) return;
  std::vector<std::optional<rate::TcpSample>> samples;
  std::uint64_t dropped = 0;
  for (const auto& s : streams) {
    samples.push_back(s ? s->tcp_sample() : std::nullopt);
    if (s) dropped += s->dropped();
  }
  rate->on_sockets(now_ns, samples);
  if (!rate_fresh) rate->on_dropped(now_ns, dropped >= dropped_seen ? dropped - dropped_seen : 0);
  rate_fresh = false;
  dropped_seen = dropped;
}

void Operator::offer_probe(std::int64_t now_ns) {
  if (!probe_stream) return;
  const std::optional<rate::TcpSample> socket = probe_stream->tcp_sample();
  std::optional<rate::ProbeDue> due;
  {
    std::lock_guard lk(rate_mutex);
    if (rate) due = rate->probe_due(now_ns, socket);
  }
  if (!due) return;
  auto c = std::make_shared<OutChunk>();
  c->prefix = protocol::encode(protocol::ProbePadding{due->id, due->bytes - kProbeOverhead});
  probe_stream->offer(std::move(c));
}

std::shared_ptr<Operator> OperatorRegistry::create() {
  auto op = std::make_shared<Operator>();
  do op->id = protocol::random_session_id();
  while (operators_.count(op->id));
  op->stream_secret = protocol::random_secret();
  op->robot_id = ++next_robot_id_;
  return op;
}

std::shared_ptr<Operator> OperatorRegistry::find(std::uint64_t id) const {
  const auto it = operators_.find(id);
  return it == operators_.end() ? nullptr : it->second;
}

void OperatorRegistry::remove(std::uint64_t id, const std::string& why) {
  const auto it = operators_.find(id);
  if (it == operators_.end()) return;
  auto op = it->second;
  operators_.erase(it);
  op->stop = true;
  for (auto& s : op->streams)
    if (s) s->close();
  if (op->probe_stream) op->probe_stream->close();
  if (on_remove_) on_remove_(*op);
  if (op->pipeline.joinable()) finished_.push_back({op, std::move(op->pipeline)});
  spdlog::info("operator {} (session {}) removed: {}; {} frames sent", op->name, id, why, op->frames.load());
}

void OperatorRegistry::remove_all(const std::string& why) {
  std::vector<std::uint64_t> ids;
  for (auto& [id, _] : operators_) ids.push_back(id);
  for (auto id : ids) remove(id, why);
}

void OperatorRegistry::join_finished(bool all) {
  std::erase_if(finished_, [all](Finished& f) {
    if (!all && !f.op->pipeline_done) return false;
    f.thread.join();
    return true;
  });
}

}  // namespace fovea::server::net
