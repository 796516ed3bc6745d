// h3dkit.limb_spec, fk, map, npr, export: the mapper's and validate's library functions, as h3d
// spec, fk, map, report and export run them.

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <tuple>
#include <vector>

#include "converters/convert_job.hpp"
#include "formats/batch.hpp"
#include "formats/error.hpp"
#include "formats/npy.hpp"
#include "mapper/angle_net.hpp"
#include "mapper/clip_mapper.hpp"
#include "mapper/kinematics.hpp"
#include "mapper/limb_spec.hpp"
#include "mapper/robot_model.hpp"
#include "python/src/arrays.hpp"
#include "python/src/bindings.hpp"
#include "python/src/clips.hpp"
#include "validate/export.hpp"
#include "validate/metrics.hpp"

namespace h3d::python {

namespace {

constexpr const char* kMotion = "(T, 263) features or (T, 22, 3) joints";

// The robot of a call (urdf=, hand=); loaded models are kept for the process, as the network is.
const mapper::RobotModel& robot(const std::string& urdf, const std::string& hand) {
  static std::mutex mu;
  static std::map<std::string, std::unique_ptr<mapper::RobotModel>> loaded;
  std::lock_guard<std::mutex> lock(mu);
  std::unique_ptr<mapper::RobotModel> owned;
  const std::string key = urdf + "\n" + hand;
  if (auto it = loaded.find(key); it != loaded.end()) return *it->second;
  const mapper::RobotModel* m;
  try {
    m = mapper::robot_for(urdf, hand, owned);
  } catch (const Error& e) {
    if (hand != "seed" && hand != "urdf") throw py::value_error(e.what());
    throw OsError(e.what());
  }
  if (!owned) return *m;
  return *(loaded[key] = std::move(owned));
}

// The network of model= ("default", "fast" or a file), loaded once per process.
const mapper::AngleNet& network(const std::string& model) {
  static std::mutex mu;
  static std::map<std::string, std::unique_ptr<mapper::AngleNet>> loaded;  // by path
  static std::map<std::string, const mapper::AngleNet*> by_name;           // by model=
  {
    std::lock_guard<std::mutex> lock(mu);
    if (auto it = by_name.find(model); it != by_name.end()) return *it->second;
  }
  const std::string path = mapper::resolve_model_path(model);
  std::lock_guard<std::mutex> lock(mu);
  auto& slot = loaded[path];
  if (!slot) {
    try {
      slot = std::make_unique<mapper::AngleNet>(mapper::AngleNet::load(path));
    } catch (const Error& e) {
      loaded.erase(path);
      throw OsError(e.what());
    }
  }
  // Loaded once per process (a file changed later is not read again).
  by_name[model] = slot.get();
  return *slot;
}

mapper::SpecOptions spec_options(const std::string& mode) {
  mapper::SpecOptions so;
  if (!mapper::parse_spec_mode(mode, &so.mode))
    throw py::value_error("mode '" + mode + "': expected heading, paper or robust");
  return so;
}

py::object json_value(const std::string& text) {
  return py::module_::import("json").attr("loads")(text);
}

}  // namespace

void bind_map(py::module_& m) {
  m.def(
      "limb_spec",
      [](const py::object& motion, const std::string& mode, const py::object& lengths,
         int threads) {
        const mapper::SpecOptions so = spec_options(mode);
        ClipBatch b = read_clips(motion, lengths, motion_layout, kMotion, "motion");
        const int n = batch::thread_count(threads);
        std::vector<converters::ClipWorkspace> ws(static_cast<std::size_t>(n));
        std::vector<converters::ClipOutput> dec(ws.size());
        converters::ClipOptions opt;
        opt.to = converters::Target::kJoints;
        run_clips(b, threads, [&](Clip& c, int w) {
          auto& cw = ws[static_cast<std::size_t>(w)];
          auto& co = dec[static_cast<std::size_t>(w)];
          cw.input = std::move(c.in);
          const std::size_t T = converters::convert_human_clip(opt, cw, co, kMotion);
          std::vector<double> spec(T * mapper::kLimbSpecSize);
          mapper::SpecReport rep;
          mapper::limb_spec(cw.joints.data(), T, so, spec.data(), &rep);
          c.out_shape = {T, 4, 7};
          c.out.assign(spec.begin(), spec.end());
          c.warnings = co.warnings;
          for (const auto& s : rep.warnings()) c.warnings.push_back(s);
        });
        return results(b);
      },
      py::arg("motion"), py::arg("mode") = "heading", py::arg("lengths") = py::none(),
      py::arg("threads") = 0);

  m.def(
      "fk",
      [](const py::object& angles, const std::string& hand, const std::string& urdf,
         const py::object& lengths, int threads) {
        const mapper::RobotModel& model = robot(urdf, hand);
        ClipBatch b = read_clips(angles, lengths, angles_layout,
                                 "(T, " + std::to_string(model.dof()) + ") joint angles", "angles");
        const int n = batch::thread_count(threads);
        std::vector<mapper::FkData<double>> fk(static_cast<std::size_t>(n));
        run_clips(b, threads, [&](Clip& c, int w) {
          std::vector<double> spec;
          const std::size_t T = mapper::robot_spec_clip(model, c.in.shape, c.in.data.data(),
                                                        fk[static_cast<std::size_t>(w)], spec,
                                                        c.warnings);
          c.out_shape = {T, 4, 7};
          c.out.assign(spec.begin(), spec.end());
        });
        return results(b);
      },
      py::arg("angles"), py::arg("hand") = "seed", py::arg("urdf") = "",
      py::arg("lengths") = py::none(), py::arg("threads") = 0);

  m.def(
      "map",
      [](const py::object& motion, const std::string& method, const py::object& model_arg,
         int refine, const py::object& mode_arg, bool summary, const std::string& hand,
         const std::string& urdf, const py::object& lengths, int threads) -> py::object {
        if (method != "net" && method != "nlopt" && method != "ceres")
          throw py::value_error("method '" + method + "': expected net, nlopt or ceres");
        if (refine < 0) throw py::value_error("refine: expected a number of evaluations >= 0");
        const bool use_net = method == "net";
        if (!use_net && !model_arg.is_none())
          throw py::value_error("model= applies to method='net'");
        const mapper::RobotModel& model = robot(urdf, hand);
        const mapper::AngleNet* net =
            use_net ? &network(model_arg.is_none() ? std::string() : model_arg.cast<std::string>())
                    : nullptr;
        if (net && static_cast<std::size_t>(net->outputs()) != model.dof())
          throw py::value_error("the model has " + std::to_string(net->outputs()) +
                                " outputs, the robot " + std::to_string(model.dof()) + " joints");
        // The spec the model was trained on (as h3d map), else heading.
        const std::string mode = !mode_arg.is_none() ? mode_arg.cast<std::string>()
                                 : net                ? net->info().spec_mode
                                                      : std::string("heading");
        const mapper::SpecOptions so = spec_options(mode);
        mapper::MappingSetup setup;
        setup.use_net = use_net;
        setup.ik.method = use_net ? mapper::IkMethod::kNlopt : mapper::parse_ik_method(method);
        setup.net = net;
        setup.refine_iterations = refine;
        ClipBatch b =
            read_clips(motion, lengths, map_input_layout,
                       "(T, 4, 7) limb specifications, (T, 22, 3) joints or (T, 263) features",
                       "motion");
        const int n = std::min<int>(batch::thread_count(threads),
                                    std::max<int>(1, static_cast<int>(b.clips.size())));
        struct Worker {
          std::unique_ptr<mapper::ClipMapper> mapper;
          mapper::MapClip clip;
        };
        // A single clip runs on the calling thread's mapper, kept between calls (the program
        // keeps one per worker over its clips, too); a batch on mappers of its own.
        const bool single = b.form == ClipBatch::Form::kOne;
        std::vector<Worker> workers(single ? 1 : static_cast<std::size_t>(n));
        static thread_local std::map<std::tuple<const void*, const void*, std::string, int>,
                                     std::unique_ptr<mapper::ClipMapper>>
            own;
        try {
          py::gil_scoped_release nogil;
          if (single) {
            auto& slot = own[{&model, net, method, refine}];
            if (!slot) slot = std::make_unique<mapper::ClipMapper>(model, setup);
          } else {
            for (Worker& w : workers) w.mapper = std::make_unique<mapper::ClipMapper>(model, setup);
          }
        } catch (const Error& e) {
          throw OsError(e.what());  // a module that cannot be loaded (Ceres)
        }
        mapper::ClipMapper* single_mapper =
            single ? own[{&model, net, method, refine}].get() : nullptr;
        std::vector<std::string> summaries(summary ? b.clips.size() : 0);
        converters::ClipOptions opt;
        opt.to = converters::Target::kJoints;
        run_clips(b, n, [&](Clip& c, int wi) {
          Worker& w = workers[static_cast<std::size_t>(wi)];
          mapper::ClipMapper& mp = single_mapper ? *single_mapper : *w.mapper;
          w.clip.clip.input = std::move(c.in);
          const std::size_t T = mp.map_clip(opt, so, w.clip);
          c.out_shape = {T, model.dof()};
          c.out = w.clip.angles;
          c.warnings = w.clip.warnings;
          if (summary)
            summaries[static_cast<std::size_t>(&c - b.clips.data())] =
                mp.summary_json(w.clip.summary, mode);
        });
        py::object angles = results(b);
        if (!summary) return angles;
        if (b.form == ClipBatch::Form::kOne) return py::make_tuple(angles, json_value(summaries[0]));
        py::list l;
        for (const std::string& s : summaries) l.append(json_value(s));
        return py::make_tuple(angles, l);
      },
      py::arg("motion"), py::arg("method") = "net", py::arg("model") = py::none(),
      py::arg("refine") = 0, py::arg("mode") = py::none(), py::arg("summary") = false,
      py::arg("hand") = "seed", py::arg("urdf") = "", py::arg("lengths") = py::none(),
      py::arg("threads") = 0);

  m.def(
      "npr",
      [](const py::object& joints, const py::object& angles, const std::string& mode,
         bool collisions, const std::string& hand, const std::string& urdf) {
        const mapper::RobotModel& model = robot(urdf, hand);
        npy::Array<double> human = to_double(joints, "joints");
        npy::Array<double> q = to_double(angles, "angles");
        validate::MetricsOptions mo;
        mo.model = &model;
        mo.spec = spec_options(mode);
        mo.collisions = collisions;
        std::string text, error;
        {
          py::gil_scoped_release nogil;
          try {
            converters::ClipWorkspace cw;
            converters::ClipOutput co;
            cw.input = std::move(human);
            converters::ClipOptions opt;
            opt.to = converters::Target::kJoints;
            const std::size_t T = converters::convert_human_clip(opt, cw, co, kMotion);
            validate::ClipInput in;
            in.name = "clip";
            in.frames = T;
            in.joints = cw.joints;
            in.warnings = co.warnings;
            std::vector<double> spec;
            std::vector<std::string> w;
            mapper::FkData<double> fk;
            const std::size_t Tq = mapper::robot_spec_clip(model, q.shape, q.data.data(), fk, spec, w);
            if (Tq != T)
              throw Error("the angles have " + std::to_string(Tq) + " frames, the motion " +
                          std::to_string(T));
            in.angles = std::move(q.data);
            text = validate::summary_json(validate::compute_clip_metrics(in, mo).summary);
          } catch (const Error& e) {
            error = e.what();
          }
        }
        if (!error.empty()) throw py::value_error(error);
        return json_value(text);
      },
      py::arg("joints"), py::arg("angles"), py::arg("mode") = "heading",
      py::arg("collisions") = true, py::arg("hand") = "seed", py::arg("urdf") = "");

  m.def(
      "export",
      [](const py::object& angles, const std::string& format, double rate_ms, double blend_s,
         double fps, const std::string& interp, const std::string& speed_limits,
         const std::string& hand, const std::string& urdf) -> py::object {
        const mapper::RobotModel& model = robot(urdf, hand);
        validate::ExportOptions opt;
        validate::ExportFormat fmt;
        try {
          fmt = validate::parse_export_format(format);
          opt.interp = validate::parse_export_interp(interp);
          opt.speed_limits = validate::parse_speed_limits(speed_limits);
        } catch (const Error& e) {
          throw py::value_error(e.what());
        }
        opt.rate_ms = rate_ms;
        opt.input_fps = fps;
        opt.blend_in_s = opt.blend_out_s = blend_s;
        std::string why;
        if (!opt.IsValid(&why)) throw py::value_error(why);
        npy::Array<double> q = to_double(angles, "angles");
        validate::ControllerClip clip;
        std::string error;
        {
          py::gil_scoped_release nogil;
          try {
            const validate::ClipExporter exporter(model, opt);
            clip = exporter.make_from_array(q.shape, q.data.data());
          } catch (const Error& e) {
            error = e.what();
          }
        }
        if (!error.empty()) throw py::value_error(error);
        for (const std::string& w : clip.warnings)
          if (PyErr_WarnEx(PyExc_UserWarning, w.c_str(), 1) != 0) throw py::error_already_set();
        if (fmt == validate::ExportFormat::kNpy)
          return to_float32({clip.rows, clip.names.size()}, clip.angles.data());
        return py::str(validate::clip_bytes(clip, fmt));
      },
      py::arg("angles"), py::arg("format") = "npy", py::arg("rate_ms") = 12.0,
      py::arg("blend_s") = 3.0, py::arg("fps") = 20.0, py::arg("interp") = "pchip",
      py::arg("speed_limits") = "strictest", py::arg("hand") = "seed", py::arg("urdf") = "");
}

}  // namespace h3d::python
