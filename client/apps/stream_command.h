// `mambabev-client stream`: one scene directory through one StreamScene call (a writer thread
// sending, the calling thread reading), one line per result on `out`, and under out_dir:
//   results.jsonl      one FrameResult per line (JSON, proto field names), in frame order
//   submission.json    the nuScenes detection submission (client/scene/submission.h); frames
//                      without an OK result get an empty list
//   bev/NNNNNN.png     top-down plot per result (client/render/bev_plot.h), with ground truth
//   cameras/NNNNNN.jpg six-camera mosaic with the projected boxes (client/render/camera_mosaic.h)
//   bev.avi            with `video`: the BEV plots as MJPG at the scene's frame rate
// and, with `mcap_path`, that file: the scene as served, for Foxglove, Lichtblick or Rerun
// (client/mcap/scene_recorder.h: the cameras as sent, calibrations, the ego, the detections)
//   e2e_predictions.json  with `forecasts` or `plan`: forecasts and plans per sample for
//                      mambabev-eval motion / planning (client/scene/e2e_predictions_writer.h);
//                      the BEV plots then draw them too
// NNNNNN is the frame's index in the scene.
//
// Pacing: as fast as the stream takes them (SceneStream's window of unanswered frames,
// ClientOptions::stream_window_frames, holds the writer back), or with `realtime` at the scene's
// own timestamps: the first frame at once, frame k at t0 + (timestamp_k - timestamp_0).
//
// The line of an OK result carries the server's latency (`server`: the result's
// timings.total_us, admitted -> result ready), this client's round trip (`client`: the frame
// queued for sending -> its result read) and their difference (`wait`: time the frame spent
// before the server admitted it, in this client's send queue and window and on the network, plus
// the result's way back), then the batch size and the server's stages. The summary
// line gives the mean and maximum of the three over the OK results.
//
// Recovery (client/scene_sender.h): a broken stream (a replica died, a proxy reset the stream,
// the server drained, or its stream limit refused the call) is opened again with backoff for the
// frames without a result, at most ClientOptions::stream_retry.max_attempts calls in a row
// without an OK result (a line on `err` per reopening); a frame of a session the replica does not
// know is resent with start_of_scene. Every frame gets exactly one line. A frame over a size
// limit ends the command with that error, naming the largest frame without a result, and
// nothing is resent. The summary line counts the results (OK, failed, without history: OK
// frames after the first that ran without the session's history) and the stream calls.
//
// Exit status: 0 when every frame got an OK result; 1 when some frame failed, the stream ended
// early, or the recording could not be finished; 2 for an unreadable scene, an output directory
// or recording that cannot be written, or forecasts /
// a plan asked of a model without that head (checked with GetModelInfo before streaming).
#pragma once

#include <ostream>
#include <string>

#include "client/mambabev_client.h"
#include "client/render/bev_plot.h"
#include "client/render/camera_mosaic.h"

namespace mambabev::client {

struct StreamCommandOptions {
  std::string scene_dir;
  std::string out_dir;
  std::string session_id;  // empty: made from the scene's name
  bool video = false;
  std::string mcap_path;  // empty: no recording
  float score_threshold = 0.0f;
  int max_detections = 0;
  bool forecasts = false;  // ask for forecasts per detection (FrameOptions.want_forecasts)
  bool plan = false;       // ask for the plan of each frame's command (FrameOptions.want_plan)
  bool realtime = false;   // send each frame at its scene timestamp (see above)
  BevPlotOptions bev;
  MosaicOptions mosaic;
};

int RunStreamCommand(MambaBevClient* client, const StreamCommandOptions& options,
                     std::ostream& out, std::ostream& err);

}  // namespace mambabev::client
