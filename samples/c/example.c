/* Loads the default model and brings a character 1.5 m forward in one second. */
#include <stdio.h>
#include <stdlib.h>
#include "rsmt.h"

int main(void) {
    rsmt_model model = 0;
    rsmt_character ch = 0;
    rsmt_model_info info = {.struct_size = sizeof info};
    rsmt_character_desc cd = {.struct_size = sizeof cd};
    rsmt_target_desc td = {.struct_size = sizeof td};
    uint32_t flags = 0, frame = 0;
    char err[512];
    if (rsmt_load_default_model(&model) != RSMT_STATUS_OK || rsmt_get_model_info(model, &info) ||
        rsmt_character_desc_default(&cd) || rsmt_create_character(model, &cd, &ch)) {
        rsmt_last_error(err, sizeof err, NULL);
        fprintf(stderr, "rsmt: %s\n", err);
        return 1;
    }
    float *pose = malloc(info.pose_floats * sizeof *pose), *target = malloc(info.pose_floats * sizeof *target);
    rsmt_step(ch, target, info.pose_floats, &flags); /* holding: the current pose */
    target[2] += 1.5f;                               /* native: +Z is the character's front */
    rsmt_target_desc_default(&td);
    td.target = target, td.pose_floats = info.pose_floats, td.seconds = 1.0f;
    td.flags = RSMT_TARGET_USE_ROOT_VELOCITY, td.root_velocity[2] = 1.0f; /* arriving at 1 m/s */
    rsmt_set_target(ch, &td);
    while (!(flags & RSMT_FLAG_ARRIVED) && rsmt_step(ch, pose, info.pose_floats, &flags) == RSMT_STATUS_OK)
        frame++;
    printf("arrived after %u frames at root (%.2f, %.2f, %.2f)\n", frame, pose[0], pose[1], pose[2]);
    free(pose), free(target);
    rsmt_destroy_all();
    return (flags & RSMT_FLAG_ARRIVED) ? 0 : 1;
}
