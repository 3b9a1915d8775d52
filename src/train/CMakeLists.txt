# Training: losses, the learning-rate schedule, checkpoints and the trainer.
rayfusion_add_library(rayfusion_train
  SRCS losses.cc lr_schedule.cc checkpoint.cc trainer.cc train_step_benchmark.cc
  DEPS rayfusion_eval)

rayfusion_add_test(train_losses_test SRCS losses_test.cc DEPS rayfusion_train)
rayfusion_add_test(train_checkpoint_test SRCS checkpoint_test.cc DEPS rayfusion_train)
rayfusion_add_test(train_trainer_test SRCS trainer_test.cc DEPS rayfusion_train)
