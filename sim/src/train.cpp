// Training the whole-body tracking policy (sim/train.hpp).

#include "sim/train.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>

#include <nlohmann/json.hpp>

#include "formats/error.hpp"
#include "formats/files.hpp"
#include "formats/npz.hpp"
#include "validate/plot.hpp"

namespace fs = std::filesystem;

namespace h3d::sim {

namespace {

using Clock = std::chrono::steady_clock;

nlohmann::json ppo_json(const nn::PpoOptions& o) {
  nlohmann::json j;
  j["actor_hidden"] = o.actor_hidden;
  j["critic_hidden"] = o.critic_hidden;
  j["activation"] = o.activation == nn::Activation::kELU    ? "elu"
                    : o.activation == nn::Activation::kReLU ? "relu"
                                                            : "none";
  j["init_std"] = o.init_std;
  j["steps_per_env"] = o.steps_per_env;
  j["epochs"] = o.epochs;
  j["minibatches"] = o.minibatches;
  j["lr"] = o.lr;
  j["desired_kl"] = o.desired_kl;
  j["clip"] = o.clip;
  j["entropy_coef"] = o.entropy_coef;
  j["value_loss_coef"] = o.value_loss_coef;
  j["gamma"] = o.gamma;
  j["lambda"] = o.lambda;
  j["max_grad_norm"] = o.max_grad_norm;
  j["normalize_obs"] = o.normalize_obs;
  j["obs_eps"] = o.obs_eps;
  j["obs_clip"] = o.obs_clip;
  return j;
}

nn::PpoOptions ppo_from_json(const nlohmann::json& j, const std::string& path) {
  nn::PpoOptions o;
  try {
    o.actor_hidden = j.at("actor_hidden").get<std::vector<int>>();
    o.critic_hidden = j.at("critic_hidden").get<std::vector<int>>();
    const std::string a = j.value("activation", "elu");
    o.activation = a == "elu" ? nn::Activation::kELU
                   : a == "relu" ? nn::Activation::kReLU
                                 : nn::Activation::kNone;
    o.normalize_obs = j.value("normalize_obs", o.normalize_obs);
    o.obs_eps = j.value("obs_eps", o.obs_eps);
    o.obs_clip = j.value("obs_clip", o.obs_clip);
    o.init_std = j.value("init_std", o.init_std);
  } catch (const nlohmann::json::exception& e) {
    throw Error(path, std::string("its policy metadata is incomplete: ") + e.what());
  }
  return o;
}

void save_tensors(const std::string& path, const std::vector<nn::Tensor>& tensors,
                  const nlohmann::json& meta) {
  npz::Writer w;
  for (const nn::Tensor& t : tensors) w.add(t.name, t.shape, t.data.data());
  const std::string m = meta.dump();
  w.add("h3d_metadata", {m.size()}, reinterpret_cast<const std::uint8_t*>(m.data()));
  w.save(path);
}

std::vector<nn::Tensor> load_tensors(const std::string& path, nlohmann::json* meta) {
  const npz::Archive a = npz::Archive::load(path);
  if (!a.contains("h3d_metadata")) throw Error(path, "is not an h3dkit policy (no h3d_metadata)");
  const auto bytes = a.get<std::uint8_t>("h3d_metadata");
  try {
    *meta = nlohmann::json::parse(std::string(bytes.data.begin(), bytes.data.end()));
  } catch (const nlohmann::json::exception& e) {
    throw Error(path, std::string("its h3d_metadata entry is not JSON: ") + e.what());
  }
  if (!meta->is_object() || !meta->contains("h3d_policy") || !meta->contains("ppo"))
    throw Error(path, "its h3d_metadata is not an h3dkit policy's");
  std::vector<nn::Tensor> out;
  for (const std::string& n : a.names()) {
    if (n == "h3d_metadata") continue;
    const auto v = a.get<double>(n);
    for (double x : v.data)
      if (!std::isfinite(x)) throw Error(path, "tensor '" + n + "' holds a non-finite value");
    out.push_back({n, v.shape, v.data});
  }
  return out;
}

nlohmann::json policy_meta(const nn::PpoOptions& o, const PolicyInfo& info, const char* kind) {
  nlohmann::json m;
  m["h3d_policy"] = kind;
  m["action_base"] = action_base_name(info.action_base);
  m["action_scale"] = info.action_scale;
  m["n_obs"] = kObsSize;
  m["n_act"] = kActionSize;
  m["ppo"] = ppo_json(o);
  return m;
}

nn::ActorCritic policy_from(const std::vector<nn::Tensor>& t, const nlohmann::json& meta,
                            const std::string& path) {
  const nn::PpoOptions o = ppo_from_json(meta.at("ppo"), path);
  const int n_obs = meta.value("n_obs", 0), n_act = meta.value("n_act", 0);
  if (n_obs != kObsSize || n_act != kActionSize)
    throw Error(path, "is a policy for " + std::to_string(n_obs) + " observations and " +
                          std::to_string(n_act) + " actions, not NAO's " +
                          std::to_string(kObsSize) + " and " + std::to_string(kActionSize));
  nn::ActorCritic ac(n_obs, n_act, o);
  // A checkpoint holds the optimiser's tensors too: the actor-critic takes its own.
  std::vector<nn::Tensor> own;
  for (const nn::Tensor& x : t)
    if (x.name.rfind("adam.", 0) != 0 && x.name.rfind("ppo.", 0) != 0) own.push_back(x);
  ac.load_state(own, path);
  return ac;
}

std::vector<std::string> split(const std::string& s, char sep) {
  std::vector<std::string> out;
  std::size_t a = 0;
  for (std::size_t b; (b = s.find(sep, a)) != std::string::npos; a = b + 1) out.push_back(s.substr(a, b - a));
  out.push_back(s.substr(a));
  return out;
}

std::string fmt(double v) {
  if (!std::isfinite(v)) return "nan";
  char b[40];
  std::snprintf(b, sizeof b, "%.9g", v);
  return b;
}

void write_curve(const std::string& path, const std::vector<IterationLog>& all) {
  validate::Series ret{"episode return", {}, {}, {31, 119, 180}, false};
  validate::Series len{"episode s", {}, {}, {214, 39, 40}, false};
  validate::Series rew{"reward x100", {}, {}, {44, 160, 44}, false};
  for (const IterationLog& l : all) {
    const double x = static_cast<double>(l.iteration);
    if (std::isfinite(l.mean_return)) {
      ret.x.push_back(x);
      ret.y.push_back(l.mean_return);
      len.x.push_back(x);
      len.y.push_back(l.mean_length_s);
    }
    rew.x.push_back(x);
    rew.y.push_back(100 * l.ppo.mean_reward);
  }
  validate::PlotOptions po;
  po.title = "h3d sim train: learning curve";
  po.x_label = "iteration";
  po.y_label = "";
  validate::line_plot_png(path, {ret, len, rew}, po);
}

}  // namespace

bool TrainOptions::IsValid(std::string* why) const {
  auto fail = [&](const std::string& w) {
    if (why) *why = w;
    return false;
  };
  if (envs < 1) return fail("--envs must be at least 1");
  if (iterations < 1) return fail("--iterations must be at least 1");
  if (checkpoint_every < 1) return fail("--checkpoint-every must be at least 1");
  if (ranks.size < 1 || ranks.rank < 0 || ranks.rank >= ranks.size)
    return fail("invalid rank " + std::to_string(ranks.rank) + " of " + std::to_string(ranks.size));
  return ppo.IsValid(why);
}

std::string train_csv_header() {
  std::string h =
      "iteration,env_steps,seconds,steps_per_s,episodes,mean_return,mean_length_s,timeouts,"
      "mean_reward,value_loss,surrogate_loss,entropy,kl,lr,grad_norm,clip_fraction,mean_std";
  for (int k = 0; k < kRewardTerms; ++k) h += std::string(",") + reward_term_name(k);
  return h + "\n";
}

std::string train_csv_row(const IterationLog& l) {
  std::string r = std::to_string(l.iteration);
  for (double v : {l.env_steps, l.seconds, l.steps_per_s, l.episodes, l.mean_return,
                   l.mean_length_s, l.timeouts, l.ppo.mean_reward, l.ppo.value_loss,
                   l.ppo.surrogate_loss, l.ppo.entropy, l.ppo.kl, l.ppo.lr, l.ppo.grad_norm,
                   l.ppo.clip_fraction, l.ppo.mean_std})
    r += "," + fmt(v);
  for (double v : l.term_means) r += "," + fmt(v);
  return r + "\n";
}

PolicyGraph policy_graph(const nn::ActorCritic& ac, const std::string& doc) {
  PolicyGraph g;
  const int n = ac.n_obs();
  g.obs_mean = Eigen::VectorXf::Zero(n);
  g.obs_std = Eigen::VectorXf::Ones(n);
  if (ac.normalize_obs) {
    // rsl_rl's normalisation: (x - mean) / (std + eps), then the clip.
    for (int i = 0; i < n; ++i) {
      g.obs_mean[i] = static_cast<float>(ac.norm.mean()[static_cast<std::size_t>(i)]);
      g.obs_std[i] = static_cast<float>(std::sqrt(ac.norm.var()[static_cast<std::size_t>(i)]) +
                                        ac.norm.eps());
    }
    g.obs_clip = static_cast<float>(std::max(0.0, ac.norm.clip()));
  }
  for (const auto& layer : ac.actor.layers) {
    g.W.push_back(layer.W.value.cast<float>());
    g.b.push_back(layer.b.value.col(0).cast<float>());
  }
  g.doc = doc;
  return g;
}

void save_policy(const nn::ActorCritic& ac, const nn::PpoOptions& o, const PolicyInfo& info,
                 const std::string& path) {
  save_tensors(path, ac.state(), policy_meta(o, info, "policy"));
}

std::string last_checkpoint(const std::string& run) {
  std::string best;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(run, ec)) {
    const std::string n = e.path().filename().string();
    if (n.rfind("checkpoint_", 0) == 0 && e.path().extension() == ".npz" && n > fs::path(best).filename().string())
      best = e.path().string();
  }
  return best;
}

nn::ActorCritic load_policy(const std::string& path, std::string* resolved, PolicyInfo* info) {
  std::string file = path;
  if (fs::is_directory(path)) {
    file = (fs::path(path) / "policy.npz").string();
    if (!fs::exists(file)) file = last_checkpoint(path);
    if (file.empty()) throw Error(path, "holds no policy.npz and no checkpoint_*.npz");
  }
  nlohmann::json meta;
  const std::vector<nn::Tensor> t = load_tensors(file, &meta);
  if (resolved) *resolved = file;
  if (info) {
    const std::string b = meta.value("action_base", "default");
    if (!parse_action_base(b, &info->action_base))
      throw Error(file, "names an unknown action_base \"" + b + "\"");
    info->action_scale = meta.value("action_scale", 0.2);
  }
  return policy_from(t, meta, file);
}

TrainResult train_policy(const mapper::RobotModel& robot, const TargetSet& targets,
                         const TrainOptions& opt_in,
                         const std::function<void(const IterationLog&)>& progress) {
  std::string why;
  if (!opt_in.IsValid(&why)) throw Error(why);
  TrainOptions opt = opt_in;
  const Ranks& R = opt.ranks;
  const bool writer = R.rank == 0 && !opt.output.empty();
  opt.ppo.shard_index = R.rank * opt.ppo.shards;
  // Environment i of rank r is global environment r * envs + i: its random streams are those of
  // a one-process run with ranks x envs environments.
  opt.env.first_env_index = static_cast<std::size_t>(R.rank) * static_cast<std::size_t>(opt.envs);
  opt.env.stagger_first_episodes = true;  // rsl_rl: learn(init_at_random_ep_len=True)

  if (writer && opt.resume.empty() && fs::is_directory(opt.output)) {
    // A new run must not mix its checkpoints with an earlier run's (--resume of the folder would
    // pick the other run's last one).
    const std::string old = last_checkpoint(opt.output);
    if (!old.empty())
      throw Error(opt.output, "already holds a training run (" + fs::path(old).filename().string() +
                                  "): continue it with --resume " + opt.output +
                                  ", or write the new run to another folder");
  }
  nn::Ppo ppo(kObsSize, kActionSize, opt.envs, opt.ppo, opt.seed);
  if (R.allreduce_mean) ppo.set_allreduce_mean(R.allreduce_mean);
  TrainResult res;
  std::vector<IterationLog> history;  // resumed runs: the curve continues
  if (!opt.resume.empty()) {
    std::string file = opt.resume;
    if (fs::is_directory(file)) {
      file = last_checkpoint(opt.resume);
      if (file.empty()) throw Error(opt.resume, "holds no checkpoint_*.npz to resume from");
    }
    nlohmann::json meta;
    const std::vector<nn::Tensor> t = load_tensors(file, &meta);
    if (meta.value("h3d_policy", "") != "checkpoint")
      throw Error(file, "is a policy, not a checkpoint: training cannot resume from it");
    if (meta.value("envs", 0) != opt.envs || meta.value("ranks", 0) != R.size)
      throw Error(file, "was written by a run with " + std::to_string(meta.value("envs", 0)) +
                            " environments on " + std::to_string(meta.value("ranks", 0)) +
                            " processes; resume it with the same --envs and ranks");
    const std::string base = meta.value("action_base", "default");
    if (base != action_base_name(opt.env.action_base))
      throw Error(file, std::string("was trained with --action-base ") + base +
                            "; resume it with the same (not " +
                            action_base_name(opt.env.action_base) + ")");
    ppo.restore(t, file);
    res.first_iteration = ppo.iteration();
  }

  VecEnv env(robot, targets, static_cast<std::size_t>(opt.envs), opt.threads, opt.env);
  // The environments' streams continue a resumed run with a new seed per iteration count.
  const std::uint64_t env_seed = opt.seed + 0x9E3779B97F4A7C15ULL * static_cast<std::uint64_t>(
                                                                       res.first_iteration);
  const std::size_t N = static_cast<std::size_t>(opt.envs);
  std::vector<float> obs(N * kObsSize), act(N * kActionSize), rew(N);
  std::vector<std::uint8_t> done(N), tout(N);
  env.reset(env_seed, obs.data());

  std::string csv = train_csv_header();
  if (writer) {
    fs::create_directories(opt.output);
    const std::string old_csv = (fs::path(opt.output) / "train.csv").string();
    if (res.first_iteration > 0 && files::exists(old_csv)) {
      // Keep the rows of the iterations before the checkpoint; the curve continues from them.
      const std::string old = files::read_text(old_csv);
      const std::vector<std::string> head = split(old.substr(0, old.find('\n')), ',');
      auto column = [&](const char* name) {
        return static_cast<std::size_t>(std::find(head.begin(), head.end(), name) - head.begin());
      };
      const std::size_t c_ret = column("mean_return"), c_len = column("mean_length_s"),
                        c_rew = column("mean_reward");
      std::size_t pos = old.find('\n');
      while (pos != std::string::npos && pos + 1 < old.size()) {
        const std::size_t e = old.find('\n', pos + 1);
        const std::string line = old.substr(pos + 1, e - pos - 1);
        pos = e;
        if (line.empty()) break;
        const std::vector<std::string> cols = split(line, ',');
        const long it = std::strtol(cols[0].c_str(), nullptr, 10);
        if (it > res.first_iteration) break;
        csv += line + "\n";
        IterationLog l;
        l.iteration = it;
        auto value = [&](std::size_t c) {
          return c < cols.size() ? std::strtod(cols[c].c_str(), nullptr)
                                 : std::numeric_limits<double>::quiet_NaN();
        };
        l.mean_return = value(c_ret);
        l.mean_length_s = value(c_len);
        l.ppo.mean_reward = value(c_rew);
        history.push_back(l);
      }
    }
  }

  const auto t0 = Clock::now();
  double env_steps = static_cast<double>(res.first_iteration) * opt.ppo.steps_per_env *
                     static_cast<double>(N) * R.size;
  PolicyInfo pinfo;
  pinfo.action_base = opt.env.action_base;
  pinfo.action_scale = opt.env.action_scale;
  nlohmann::json meta = policy_meta(opt.ppo, pinfo, "checkpoint");
  meta["envs"] = opt.envs;
  meta["ranks"] = R.size;
  meta["seed"] = opt.seed;
  long checkpoint_it = -1;
  auto write_checkpoint = [&](long it) {
    checkpoint_it = it;
    char name[64];
    std::snprintf(name, sizeof name, "checkpoint_%06ld.npz", it);
    res.checkpoint = (fs::path(opt.output) / name).string();
    save_tensors(res.checkpoint, ppo.checkpoint(), meta);
  };
  for (long it = res.first_iteration; it < opt.iterations; ++it) {
    const auto ti = Clock::now();
    for (int s = 0; s < opt.ppo.steps_per_env; ++s) {
      ppo.act(obs.data(), act.data());
      env.step(act.data(), obs.data(), rew.data(), done.data(), tout.data());
      ppo.record(rew.data(), done.data(), tout.data());
    }
    IterationLog l;
    l.ppo = ppo.update(obs.data());
    l.iteration = l.ppo.iteration;
    // Episode figures over every rank: sums and counts all-reduced.
    std::vector<double> ep(4 + kRewardTerms, 0.0);
    for (const EpisodeRecord& e : env.take_episodes()) {
      ep[0] += 1;
      ep[1] += e.total;
      ep[2] += e.steps * env.dt();
      ep[3] += e.timeout ? 1 : 0;
      for (int k = 0; k < kRewardTerms; ++k) ep[4 + static_cast<std::size_t>(k)] += e.sums[static_cast<std::size_t>(k)];
    }
    if (R.allreduce_sum) R.allreduce_sum(ep.data(), ep.size());
    l.episodes = ep[0];
    const double nan = std::numeric_limits<double>::quiet_NaN();
    l.mean_return = ep[0] > 0 ? ep[1] / ep[0] : nan;
    l.mean_length_s = ep[0] > 0 ? ep[2] / ep[0] : nan;
    l.timeouts = ep[0] > 0 ? ep[3] / ep[0] : nan;
    for (int k = 0; k < kRewardTerms; ++k)
      l.term_means[static_cast<std::size_t>(k)] = ep[0] > 0 ? ep[4 + static_cast<std::size_t>(k)] / ep[0] : nan;
    const double steps = static_cast<double>(opt.ppo.steps_per_env) * static_cast<double>(N) * R.size;
    env_steps += steps;
    l.env_steps = env_steps;
    l.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
    l.steps_per_s = steps / std::max(1e-9, std::chrono::duration<double>(Clock::now() - ti).count());
    res.log.push_back(l);
    history.push_back(l);
    if (writer) {
      csv += train_csv_row(l);
      if (l.iteration % opt.checkpoint_every == 0 || l.iteration == opt.iterations) {
        write_checkpoint(l.iteration);
        files::write_atomic((fs::path(opt.output) / "train.csv").string(), csv);
      }
    }
    if (progress) progress(l);
  }
  res.model = ppo.model();
  if (R.size > 1 && R.allreduce_mean && R.allreduce_sum) {
    std::vector<double> p, mean;
    for (const nn::Tensor& t : res.model.state()) p.insert(p.end(), t.data.begin(), t.data.end());
    mean = p;
    R.allreduce_mean(mean.data(), mean.size());
    double dev = 0;
    for (std::size_t i = 0; i < p.size(); ++i) dev = std::max(dev, std::abs(p[i] - mean[i]));
    std::vector<double> all(static_cast<std::size_t>(R.size), 0.0);
    all[static_cast<std::size_t>(R.rank)] = dev;
    R.allreduce_sum(all.data(), all.size());
    res.rank_max_deviation = *std::max_element(all.begin(), all.end());
  }
  if (writer) {
    if (checkpoint_it != ppo.iteration()) write_checkpoint(ppo.iteration());
    files::write_atomic((fs::path(opt.output) / "train.csv").string(), csv);
    save_policy(res.model, opt.ppo, pinfo, (fs::path(opt.output) / "policy.npz").string());
    PolicyGraph graph = policy_graph(res.model,
                                   "h3dkit NAO whole-body tracking policy, " +
                                       std::to_string(ppo.iteration()) +
                                       " PPO iterations. Joint command (rad, joint map order) = " +
                                       (pinfo.action_base == ActionBase::kTarget
                                            ? std::string("the target")
                                        : pinfo.action_base == ActionBase::kTargetArms
                                            ? std::string("the target (arms) / the default pose (legs)")
                                        : pinfo.action_base == ActionBase::kTargetBalanced
                                            ? std::string(
                                                  "the balanced target (obs [3,24)): arms as "
                                                  "given; legs left-right symmetric (pitch joints "
                                                  "the two legs' mean, roll joints +-(L - R) / 2, "
                                                  "a hip roll inward moved to the ankle roll); "
                                                  "LHipYawPitch within +-0.1 rad; both ankle "
                                                  "pitches turned by one angle (at most 1.6 rad) that "
                                                  "puts the static centre of mass, feet flat, over "
                                                  "the middle of the feet; the leg joints then "
                                                  "through a first-order low-pass of 0.1 s "
                                                  "restarted every episode")
                                            : std::string("the default pose")) +
                                       " + " + std::to_string(pinfo.action_scale) + " x actions");
    graph.metadata = {{"h3d_action_base", action_base_name(pinfo.action_base)},
                      {"h3d_action_scale", std::to_string(pinfo.action_scale)}};
    write_policy_onnx(graph, (fs::path(opt.output) / "policy.onnx").string());
    write_curve((fs::path(opt.output) / "train.png").string(), history);
  }
  return res;
}

}  // namespace h3d::sim
