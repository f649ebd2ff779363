// SPDX-License-Identifier: Apache-2.0
// End-to-end: the procedural room (24 views at 128x128) trained with the library's defaults
// reaches >= 28 dB PSNR on its held-out views. The 4-minute budget on 2 cores is measured by
// bench_train (docs/benchmarks.md), not here: CI timings vary with load. Results depend on the
// thread count (per-thread gradient sums), so the test pins it to 2, as on the CI machine.
#include <doctest/doctest.h>

#include <cstdlib>
#include <string>

#include "langsvr/train/data_source.h"
#include "langsvr/train/trainer.h"

using namespace langsvr;

TEST_CASE("procedural room: default training reaches >= 28 dB held-out PSNR in 1500 iterations") {
    const char* threads = std::getenv("LANGSVR_NUM_THREADS");
    if (!threads || std::string(threads) != "2")
        MESSAGE("LANGSVR_NUM_THREADS is not 2 (ctest sets it): the numbers may differ slightly from the record");
    const Dataset data = open_dataset("synth");
    REQUIRE(data.train.size() == 21);
    REQUIRE(data.test.size() == 3);
    TrainOptions options = default_train_options(data, 1500);
    // RGB reconstruction only: language training does not move the geometry (its own tests live
    // in tests/unit/train), so leaving it out keeps this test's result and saves CI time.
    options.feature_dim = 0;
    Trainer trainer(data, options);
    trainer.run();
    const EvalResult held_out = evaluate_views(trainer.scene(), data.test, trainer.render_settings());
    MESSAGE("held-out PSNR " << held_out.psnr << " dB, SSIM " << held_out.ssim << ", " << trainer.scene().num_voxels()
                             << " voxels, " << trainer.state().elapsed_seconds << " s of training");
    CHECK(held_out.views == 3);
    CHECK(held_out.psnr >= 28.0);
    CHECK(held_out.ssim >= 0.85);
}
