// fovea_linkem: a packet-level link emulator on an NFQUEUE queue (constant one-way delay and
// random loss), for kernels without `tc netem`. iptables sends the packets of one direction of a
// link to the queue (`-j NFQUEUE --queue-num N`); for each packet this program either drops it
// (with probability LOSS, from a seeded PRNG so runs repeat) or holds it and accepts it DELAY_MS
// after it arrived. One delay for every packet keeps them in order: the held packets are a FIFO
// and the head is always the next one due.
//
//   fovea_linkem --queue N --delay-ms D [--loss P] [--seed S]
//
// Prints `ready` on stdout once bound to the queue; on SIGTERM or SIGINT accepts what it still
// holds, prints its counters on stderr and exits 0; SIGUSR1 prints the counters without exiting.
// Bad arguments: one error line on stderr, exit 2. Needs CAP_NET_ADMIN in the queue's namespace.
#include <libnetfilter_queue/libnetfilter_queue.h>
#include <arpa/inet.h>
#include <linux/netfilter.h>
#include <poll.h>
#include <signal.h>
#include <sys/signalfd.h>
#include <sys/socket.h>
#include <sys/timerfd.h>
#include <time.h>
#include <unistd.h>

#include <cerrno>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <deque>
#include <string>

namespace {

struct Args {
  unsigned queue = 0;
  double delay_ms = -1;
  double loss = 0;
  std::uint64_t seed = 1;
};

[[noreturn]] void usage_error(const std::string& msg) {
  std::fprintf(stderr, "fovea_linkem: %s (usage: fovea_linkem --queue N --delay-ms D [--loss P] [--seed S])\n",
               msg.c_str());
  std::exit(2);
}

double parse_number(const char* name, const char* text, double lo, double hi) {
  char* end = nullptr;
  errno = 0;
  const double v = std::strtod(text, &end);
  if (errno != 0 || end == text || *end != '\0' || !(v >= lo && v <= hi)) {
    char range[64];
    std::snprintf(range, sizeof range, "[%g, %g]", lo, hi);
    usage_error(std::string(name) + " must be a number in " + range + ", got '" + text + "'");
  }
  return v;
}

Args parse_args(int argc, char** argv) {
  Args a;
  bool have_queue = false;
  for (int i = 1; i < argc; ++i) {
    const std::string opt = argv[i];
    if (opt == "-h" || opt == "--help") {
      std::printf("usage: fovea_linkem --queue N --delay-ms D [--loss P] [--seed S]\n"
                  "  --queue N     NFQUEUE queue number (0-65535)\n"
                  "  --delay-ms D  constant delay added to every accepted packet, milliseconds\n"
                  "  --loss P      probability of dropping a packet, 0-1 (default 0)\n"
                  "  --seed S      seed of the loss PRNG (default 1)\n");
      std::exit(0);
    }
    if (opt != "--queue" && opt != "--delay-ms" && opt != "--loss" && opt != "--seed")
      usage_error("unknown argument '" + opt + "'");
    if (i + 1 >= argc) usage_error(opt + " needs a value");
    const char* v = argv[++i];
    if (opt == "--queue") {
      a.queue = static_cast<unsigned>(parse_number("--queue", v, 0, 65535));
      if (a.queue != std::strtod(v, nullptr)) usage_error("--queue must be an integer");
      have_queue = true;
    } else if (opt == "--delay-ms") {
      a.delay_ms = parse_number("--delay-ms", v, 0, 10000);
    } else if (opt == "--loss") {
      a.loss = parse_number("--loss", v, 0, 1);
    } else {
      char* end = nullptr;
      errno = 0;
      a.seed = std::strtoull(v, &end, 10);
      if (errno != 0 || end == v || *end != '\0' || v[0] == '-') usage_error(std::string("--seed must be an unsigned integer, got '") + v + "'");
    }
  }
  if (!have_queue) usage_error("--queue is required");
  if (a.delay_ms < 0) usage_error("--delay-ms is required");
  return a;
}

// splitmix64: small, fast and the same sequence on every platform for a given seed.
struct Prng {
  std::uint64_t s;
  double uniform() {  // [0, 1)
    std::uint64_t z = (s += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    z ^= z >> 31;
    return static_cast<double>(z >> 11) * 0x1.0p-53;
  }
};

std::int64_t now_ns() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return std::int64_t{ts.tv_sec} * 1000000000 + ts.tv_nsec;
}

struct Held {
  std::uint32_t id;
  std::int64_t due_ns;
};

struct State {
  nfq_q_handle* qh = nullptr;
  Prng prng{};
  double loss = 0;
  std::int64_t delay_ns = 0;
  std::deque<Held> held;
  std::uint64_t packets = 0, dropped = 0, max_held = 0, verdict_errors = 0, recv_overruns = 0;
  std::int64_t max_late_ns = 0;  // how far after its due time a packet was released, at worst
  std::uint64_t late_1ms = 0;     // packets released more than 1 ms after their due time
};

int on_packet(nfq_q_handle* qh, nfgenmsg*, nfq_data* nfa, void* data) {
  auto& st = *static_cast<State*>(data);
  const nfqnl_msg_packet_hdr* ph = nfq_get_msg_packet_hdr(nfa);
  if (ph == nullptr) return 0;
  const std::uint32_t id = ntohl(ph->packet_id);
  ++st.packets;
  if (st.loss > 0 && st.prng.uniform() < st.loss) {
    ++st.dropped;
    if (nfq_set_verdict(qh, id, NF_DROP, 0, nullptr) < 0) ++st.verdict_errors;
    return 0;
  }
  st.held.push_back({id, now_ns() + st.delay_ns});
  if (st.held.size() > st.max_held) st.max_held = st.held.size();
  return 0;
}

// Accepts every held packet due by `now` with one batch verdict (it covers all queued ids up to the
// last one; the dropped ones already left the kernel's queue).
void release_due(State& st, std::int64_t now) {
  std::uint32_t last = 0;
  bool any = false;
  while (!st.held.empty() && st.held.front().due_ns <= now) {
    const std::int64_t late = now - st.held.front().due_ns;
    if (late > st.max_late_ns) st.max_late_ns = late;
    if (late > 1000000) ++st.late_1ms;
    last = st.held.front().id;
    any = true;
    st.held.pop_front();
  }
  if (any && nfq_set_verdict_batch(st.qh, last, NF_ACCEPT) < 0) ++st.verdict_errors;
}

// Arms the timer for the head of the queue (disarms it when nothing is held); `armed` is the due
// time it is set to, so that an unchanged head costs no system call.
void arm_timer(int tfd, const State& st, std::int64_t& armed) {
  const std::int64_t due = st.held.empty() ? 0 : st.held.front().due_ns;
  if (due == armed) return;
  itimerspec its{};  // all zero disarms
  its.it_value.tv_sec = due / 1000000000;
  its.it_value.tv_nsec = due % 1000000000;
  timerfd_settime(tfd, TFD_TIMER_ABSTIME, &its, nullptr);
  armed = due;
}

void print_counters(const State& st, unsigned queue) {
  const double pct = st.packets ? 100.0 * static_cast<double>(st.dropped) / static_cast<double>(st.packets) : 0.0;
  std::fprintf(stderr,
               "fovea_linkem: queue %u packets %llu dropped %llu (%.3f %%) max_held %llu max_late_us %.0f"
               " late_1ms %llu verdict_errors %llu recv_overruns %llu\n",
               queue, static_cast<unsigned long long>(st.packets), static_cast<unsigned long long>(st.dropped), pct,
               static_cast<unsigned long long>(st.max_held), static_cast<double>(st.max_late_ns) / 1e3,
               static_cast<unsigned long long>(st.late_1ms),
               static_cast<unsigned long long>(st.verdict_errors), static_cast<unsigned long long>(st.recv_overruns));
}

[[noreturn]] void fail(const char* what) {
  std::fprintf(stderr, "fovea_linkem: %s: %s\n", what, std::strerror(errno));
  std::exit(1);
}

}  // namespace

int main(int argc, char** argv) {
  const Args args = parse_args(argc, argv);
  State st;
  st.prng.s = args.seed;
  st.loss = args.loss;
  st.delay_ns = static_cast<std::int64_t>(args.delay_ms * 1e6);

  sigset_t sigs;
  sigemptyset(&sigs);
  sigaddset(&sigs, SIGTERM);
  sigaddset(&sigs, SIGINT);
  sigaddset(&sigs, SIGUSR1);
  if (sigprocmask(SIG_BLOCK, &sigs, nullptr) < 0) fail("sigprocmask");
  const int sfd = signalfd(-1, &sigs, SFD_CLOEXEC | SFD_NONBLOCK);
  const int tfd = timerfd_create(CLOCK_MONOTONIC, TFD_CLOEXEC | TFD_NONBLOCK);
  if (sfd < 0 || tfd < 0) fail("signalfd/timerfd");

  nfq_handle* h = nfq_open();
  if (h == nullptr) fail("nfq_open");
  st.qh = nfq_create_queue(h, static_cast<std::uint16_t>(args.queue), &on_packet, &st);
  if (st.qh == nullptr) fail("binding the queue (another process on it? CAP_NET_ADMIN?)");
  // Only the metadata (the packet id) is needed; no payload crosses to userspace.
  if (nfq_set_mode(st.qh, NFQNL_COPY_META, 0) < 0) fail("nfq_set_mode");
  // Room for everything in flight on a fast link: 1 Gbit/s of MTU packets for 1 s is ~83k.
  if (nfq_set_queue_maxlen(st.qh, 131072) < 0) fail("nfq_set_queue_maxlen");
  // Fail-open off: when the queue is full the kernel drops (as a full link would) instead of
  // letting packets through undelayed.
  if (nfq_set_queue_flags(st.qh, NFQA_CFG_F_FAIL_OPEN, 0) < 0) fail("nfq_set_queue_flags");
  nfnl_rcvbufsiz(nfq_nfnlh(h), 16 << 20);  // SO_RCVBUFFORCE as root: bursts must not overrun it
  const int nfd = nfq_fd(h);

  std::printf("ready\n");
  std::fflush(stdout);

  alignas(nlmsghdr) static char buf[65536];
  pollfd fds[3] = {{nfd, POLLIN, 0}, {tfd, POLLIN, 0}, {sfd, POLLIN, 0}};
  std::int64_t armed = 0;
  for (bool running = true; running;) {
    if (poll(fds, 3, -1) < 0) {
      if (errno == EINTR) continue;
      fail("poll");
    }
    if (fds[0].revents & POLLIN) {
      for (;;) {
        const ssize_t n = recv(nfd, buf, sizeof buf, MSG_DONTWAIT);
        if (n < 0) {
          if (errno == ENOBUFS) {  // the kernel could not deliver some packets to us: it dropped them
            ++st.recv_overruns;
            continue;
          }
          if (errno == EAGAIN || errno == EINTR) break;
          fail("recv");
        }
        nfq_handle_packet(h, buf, static_cast<int>(n));
      }
    }
    if (fds[2].revents & POLLIN) {
      signalfd_siginfo si{};
      while (read(sfd, &si, sizeof si) == static_cast<ssize_t>(sizeof si)) {
        if (si.ssi_signo == SIGUSR1)
          print_counters(st, args.queue);
        else
          running = false;
      }
    }
    if (fds[1].revents & POLLIN) {
      std::uint64_t expirations = 0;
      [[maybe_unused]] const ssize_t r = read(tfd, &expirations, sizeof expirations);
    }
    release_due(st, now_ns());
    arm_timer(tfd, st, armed);
  }
  // Let go of what is still held rather than have the kernel drop it when the queue unbinds.
  if (!st.held.empty()) nfq_set_verdict_batch(st.qh, st.held.back().id, NF_ACCEPT);
  print_counters(st, args.queue);
  nfq_destroy_queue(st.qh);
  nfq_close(h);
  return 0;
}
