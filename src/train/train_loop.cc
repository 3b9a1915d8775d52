#include "train/train_loop.h"

namespace rayfusion {

using Clock = std::chrono::steady_clock;

double TrainClock::ElapsedS() const {
  return before_s + std::chrono::duration<double>(Clock::now() - start).count();
}

void TrainLoop::Run(TrainLoopState& s, const std::function<void(int64_t, int64_t)>& start_epoch,
                    const std::function<bool(TrainLoopState&)>& step) {
  for (TrainHook* h : hooks_) h->BeforeTrain(s);
  for (int64_t epoch = s.progress.epoch; epoch < s.epochs && !s.stop; ++epoch) {
    s.progress.epoch = epoch;
    start_epoch(epoch, s.progress.batch_in_epoch);
    while (true) {
      for (TrainHook* h : hooks_) h->BeforeStep(s);
      if (!step(s)) break;
      for (TrainHook* h : hooks_) h->AfterStep(s);
      if (s.stop) {
        s.stopped_early = epoch + 1 < s.epochs || s.progress.batch_in_epoch < s.batches_per_epoch;
        break;
      }
    }
    if (!s.stop) {
      ++s.epochs_completed;
      s.progress.batch_in_epoch = 0;
      if (epoch + 1 < s.epochs) s.progress.epoch = epoch + 1;
      for (TrainHook* h : hooks_) h->AfterEpoch(s);
    }
  }
  if (!s.stop) s.progress.epoch = s.epochs;
  for (TrainHook* h : hooks_) h->AfterTrain(s);
}

bool TrainLoop::StopVote(const TrainLoopState& s) const {
  bool stop = false;
  for (const TrainHook* h : hooks_) stop = h->StopVote(s) || stop;
  return stop;
}

void TrainLoop::AfterBackward(TrainLoopState& s) {
  for (TrainHook* h : hooks_) h->AfterBackward(s);
}

}  // namespace rayfusion
